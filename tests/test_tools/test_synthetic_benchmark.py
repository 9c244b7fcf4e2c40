"""The main job (tools/demo.py) and the benchmark behind it, at tiny sizes:
320 x 240 frames, a 128 x 96 canvas, a few iterations per method."""
import importlib
import json
import os.path as osp

import cv2
import pytest

from zoomdet_mm.benchmark import GOALS
from zoomdet_mm.benchmark.pictures import PICTURE_CELL
from zoomdet_mm.visualization import FOUND_COLOR, MISSED_COLOR

TITLE_BAR, GUTTER = 24, 6  # px, the layout of panel_grid

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TINY = ['--num-train', '4', '--num-val', '2', '--num-test', '2',
        '--frame-size', '320', '240', '--canvas', '128', '96',
        '--log-interval', '1', '--timing-images', '2',
        # a barely trained FCOS scores below the configs' 0.05: keep every
        # box, so that CocoMetric has results to score
        '--cfg-options', 'model.test_cfg.score_thr=0.0']


def assert_zooms(zoom: dict, *uniform: dict, identity: tuple = ()) -> None:
    """The zoom row magnifies the small test boxes (ZR_s and ZRbox_s
    above 1); the rows without a zoom at test give exactly 1.00, and those
    whose test zoom is the identity grid (``identity``) 1 up to float32
    rounding (their box ratio is computed through the grid)."""
    for name in ('zoom/ZR_s', 'zoom/ZRbox_s'):
        assert zoom['metrics'][name] > 1.0, (name, zoom['metrics'][name])
        for run in uniform:
            assert run['metrics'][name] == 1.0, (run['method'], name)
        for run in identity:
            assert run['metrics'][name] == pytest.approx(1.0, abs=1e-6), (
                run['method'], name)


@pytest.fixture
def tools(monkeypatch):
    monkeypatch.syspath_prepend(osp.join(REPO, 'tools'))
    return importlib.import_module


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    """tools/demo.py at tiny sizes: 4 iterations, one picture."""
    root = tmp_path_factory.mktemp('demo')
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(osp.join(REPO, 'tools'))
        results = importlib.import_module('demo').main([
            '--data', str(root / 'data'), '--out', str(root / 'out'),
            '--iters', '4', '--pictures', '1', *TINY])
    return root / 'out', results


@pytest.fixture(scope='module')
def benchmark_run(tmp_path_factory):
    """Every default row at tiny sizes, 3 iterations, then the same call
    again (which must reuse every run), then again with ``--retime``; and
    the tool's module."""
    root = tmp_path_factory.mktemp('benchmark')
    argv = ['--data', str(root / 'data'), '--out', str(root / 'out'),
            '--iters', '3', '--seeds', '0', '--timing-steps', '2',
            '--pictures', '0', *TINY]
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(osp.join(REPO, 'tools'))
        bench = importlib.import_module('synthetic_benchmark')
        first = bench.main(argv)
        stamps = {p: p.stat().st_mtime_ns
                  for p in (root / 'out').glob('*/result.json')}
        second = bench.main(argv)
        table = (root / 'out' / 'results.md').read_text()
        unchanged = {p: p.stat().st_mtime_ns for p in stamps}
        timings = {p: p.stat().st_mtime_ns for p in (root / 'out').glob(
            '*.json') if p.name.startswith(('compute_match', 'cost'))}
        bench.main(argv + ['--retime'])
        retimed = {p: p.stat().st_mtime_ns for p in timings}
        kept = {p: p.stat().st_mtime_ns for p in stamps
                if 'uniform-matched' not in str(p)}
    return (root / 'out', first, second, stamps, bench,
            (table, unchanged, timings, retimed, kept))


def test_demo_trains_and_scores_both_rows_on_the_test_split(demo_run):
    out, results = demo_run
    runs = {r['method']: r for r in results['runs']}
    assert list(runs) == ['uniform', 'zoomdet']
    for run in runs.values():
        assert run['seed'] == 0 and run['iters'] == 4
        assert run['split'] == 'test'
        assert run['s_per_iter'] > 0
        work_dir = out / f"{run['method']}_seed0"
        assert (work_dir / 'iter_4.pth').is_file()
    # the uniform resize is the identity zoom: exactly 1 by both ratios;
    # after 4 steps the learned zoom magnifies the small boxes
    assert_zooms(runs['zoomdet'], runs['uniform'])
    assert results['settings']['split'] == 'test'
    assert results['settings']['canvas'] == [128, 96]
    assert results['settings']['cfg_options'] == {
        'model.test_cfg.score_thr': 0.0}
    # the test split has its own frames: 2 frames scored
    assert results['settings']['data']['counts']['test']['frames'] == 2


def test_demo_writes_results_cost_and_pictures(demo_run):
    out, results = demo_run
    on_disk = json.loads((out / 'results.json').read_text())
    assert on_disk['summary'].keys() == {'uniform', 'zoomdet'}
    table = (out / 'results.md').read_text()
    assert 'scored on the test split' in table
    for column in ('AP', 'AP50', 'AP75', 'AP_s', 'AP_m', 'ZR_s', 'ZR_m',
                   'ZRbox_s', 's/iter', 'GFLOPs', 'ms/image'):
        assert f' {column} |' in table
    assert '| zoomdet | 0 |' in table
    cost = {m: s['cost'] for m, s in results['summary'].items()}
    # same detector on the same canvas; ZoomDet adds its offset network
    assert cost['zoomdet']['params'] > cost['uniform']['params']
    assert cost['zoomdet']['flops'] > cost['uniform']['flops']
    assert all(c['ms_per_image'] > 0 for c in cost.values())
    (picture, ) = results['pictures']
    image = cv2.imread(picture)
    # a grid: GT, each row's found / missed GT, the zoom row's canvas and
    # magnification, in 3 columns
    assert image is not None and image.shape[0] > image.shape[1] / 2
    # each row's panel shows the GT boxes in its crop, found or missed
    cell_w, cell_h = PICTURE_CELL
    for column in (1, 2):
        x0 = column * (cell_w + GUTTER)
        panel = image[TITLE_BAR:TITLE_BAR + cell_h, x0:x0 + cell_w]
        marked = [(panel == c).all(axis=-1).sum()
                  for c in (FOUND_COLOR, MISSED_COLOR)]
        assert sum(marked) > 0, column


def test_benchmark_rows_compute_matching_and_resuming(benchmark_run):
    out, first, second, stamps, _, (table, unchanged, *_) = benchmark_run
    runs = {r['method']: r for r in first['runs']}
    assert list(runs) == ['uniform', 'uniform-matched', 'zoomdet',
                          'random-warp']
    timing = first['settings']['train_step']
    # the ratio is the two measured train steps' (zoomdet / uniform), and
    # the matched row's iterations are --iters times it
    assert timing['uniform_s'] > 0 and timing['zoomdet_s'] > 0
    ratio = timing['ratio']
    assert ratio == pytest.approx(timing['zoomdet_s'] / timing['uniform_s'])
    # the spread of the paired ratios is recorded (its arithmetic is
    # unit-tested in test_apis/test_cost.py)
    assert len(timing['ratio_quartiles']) == 3
    assert runs['uniform-matched']['iters'] == max(1, round(3 * ratio))
    assert runs['uniform']['iters'] == runs['zoomdet']['iters'] == 3
    assert runs['random-warp']['iters'] == 3
    # every row that trains a config of its own has its step timed
    # against ZoomDet's; its train compute is iterations x step over
    # ZoomDet's
    ratios = first['settings']['train_step_ratios']
    assert set(ratios) == {'uniform', 'random-warp'}
    assert ratios['uniform'] == timing
    compute = {m: first['summary'][m]['train_compute'] for m in runs}
    assert compute['zoomdet'] == 1.0
    assert compute['uniform'] == pytest.approx(1 / ratio)
    assert compute['uniform-matched'] == pytest.approx(
        runs['uniform-matched']['iters'] / 3 / ratio)
    assert compute['random-warp'] == pytest.approx(
        ratios['random-warp']['random-warp_s']
        / ratios['random-warp']['zoomdet_s'])
    # the uniform rows never zoom: exactly 1; the control warps in training
    # only (at test the identity grid): 1 up to rounding; after its 3 steps the
    # learned zoom magnifies the small boxes
    assert_zooms(runs['zoomdet'], runs['uniform'], runs['uniform-matched'],
                 identity=(runs['random-warp'], ))
    # the summary is the runs' (one seed: mean = the run, std 0), the
    # cost of every row is measured, and every goal gets its line
    summary = first['summary']
    assert list(summary) == list(runs)
    for method, run in runs.items():
        row = summary[method]
        assert row['seeds'] == [0] and row['iters'] == run['iters']
        assert row['ZR_s'] == dict(mean=run['metrics']['zoom/ZR_s'], std=0.0,
                                   min=run['metrics']['zoom/ZR_s'],
                                   max=run['metrics']['zoom/ZR_s'])
        ap = run['metrics']['coco/bbox_mAP']
        assert row['AP']['mean'] == pytest.approx(100 * ap if ap >= 0 else ap)
        assert row['cost']['flops'] > 0 and row['cost']['ms_per_image'] > 0
    goals = [g.split(':')[0] for g in first['goals']]
    # every goal whose rows ran (not the other generators here)
    assert goals == [text for text, other, *_ in GOALS
                     if other is None or other in runs] + [
        'train-step ratio zoomdet / uniform', 'inference ratio zoomdet / '
        'uniform (end to end)']
    for method, run in runs.items():  # the table of the second call
        assert (f"| {method} | {run['iters']} | "
                f"{compute[method]:.2f}x | ") in table, method
    # the second call trained nothing and measured nothing again
    assert unchanged == stamps
    assert len(stamps) == 4
    assert second['runs'] == first['runs']
    assert second['settings']['train_step'] == first['settings'][
        'train_step']
    assert second['summary'] == first['summary']
    assert len(summary['zoomdet']['cost']['ratio_to_uniform_quartiles']) == 3
    assert 'ratio_to_uniform_quartiles' not in summary['uniform']['cost']


def test_retime_measures_again_and_trains_nothing_it_need_not(
        benchmark_run):
    """``--retime``: the stored train-step and inference timings are
    measured again (their keys do not see the code); the runs whose
    iterations did not depend on them are reused."""
    _, _, _, stamps, _, (_, _, timings, retimed, kept) = benchmark_run
    names = sorted(p.name for p in timings)
    assert names == ['compute_match.json', 'compute_match_random-warp.json',
                     'cost.json']
    assert all(retimed[p] != timings[p] for p in timings)
    assert len(kept) == 3  # uniform, zoomdet, random-warp
    assert all(kept[p] == stamps[p] for p in kept)


def test_extra_row_needs_an_existing_config(tools, tmp_path):
    bench = tools('synthetic_benchmark')
    with pytest.raises(SystemExit, match='NAME=CONFIG'):
        bench.main(['--method', f'no-such-row={tmp_path / "missing.py"}'])
    with pytest.raises(SystemExit, match='unknown --methods'):
        bench.main(['--methods', 'no-such-row'])
