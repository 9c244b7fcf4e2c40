"""The main job (tools/demo.py) and the benchmark behind it, at tiny sizes:
320 x 240 frames, a 128 x 96 canvas, a few iterations per method."""
import importlib
import json
import os.path as osp

import cv2
import pytest

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TINY = ['--num-train', '4', '--num-val', '2', '--num-test', '2',
        '--frame-size', '320', '240', '--canvas', '128', '96',
        '--log-interval', '1', '--timing-images', '2',
        # a barely trained FCOS scores below the configs' 0.05: keep every
        # box, so that CocoMetric has results to score
        '--cfg-options', 'model.test_cfg.score_thr=0.0']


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
    # the uniform resize is the identity zoom: exactly 1; the learned zoom
    # has moved after 4 steps
    assert runs['uniform']['metrics']['zoom/ZR_s'] == 1.0
    assert runs['zoomdet']['metrics']['zoom/ZR_s'] != 1.0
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
    # a grid: GT, two rows' predictions, the zoom row's canvas and
    # magnification, in 3 columns
    assert image is not None and image.shape[0] > image.shape[1] / 2


def test_benchmark_rows_compute_matching_and_resuming(benchmark_run):
    out, first, second, stamps, bench, (table, unchanged, *_) = \
        benchmark_run
    runs = {r['method']: r for r in first['runs']}
    assert list(runs) == ['uniform', 'uniform-matched', 'zoomdet',
                          'random-warp']
    timing = first['settings']['train_step']
    # the ratio is the two measured train steps' (zoomdet / uniform), and
    # the matched row's iterations are --iters times it
    assert timing['uniform_s'] > 0 and timing['zoomdet_s'] > 0
    ratio = timing['ratio']
    assert ratio == pytest.approx(timing['zoomdet_s'] / timing['uniform_s'])
    # the spread of the ratios of the steps run side by side
    q1, median, q3 = timing['ratio_quartiles']
    assert 0 < q1 <= median <= q3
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
    # the uniform rows never zoom, and the control warps in training only
    # (at test it is the identity): exactly 1; the learned zoom has moved
    # after its 3 steps
    for method in ('uniform', 'uniform-matched', 'random-warp'):
        assert runs[method]['metrics']['zoom/ZR_s'] == 1.0, method
    assert runs['zoomdet']['metrics']['zoom/ZR_s'] != 1.0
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
    assert goals == [text for text, other, *_ in bench.GOALS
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
    q1, median, q3 = summary['zoomdet']['cost']['ratio_to_uniform_quartiles']
    assert 0 < q1 <= median <= q3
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


def test_a_changed_setting_trains_again(tools, tmp_path):
    bench = tools('synthetic_benchmark')
    cfgs = [bench.load_config(bench.METHODS['zoomdet'].config,
                              str(tmp_path), (128, 96), (320, 240), 3, 0,
                              str(tmp_path / 'w'), options=options)
            for options in ({}, {'model.data_preprocessor.downsample': 4.0})]
    keys = [bench.run_key(c, {}) for c in cfgs]
    assert keys[0] != keys[1]
    assert bench.run_key(cfgs[0], {}) == keys[0]
    assert bench.run_key(cfgs[0], {'seed': 1}) != keys[0]


def test_val_split_is_for_choosing_test_for_reporting(tools, tmp_path):
    bench = tools('synthetic_benchmark')
    common = (bench.METHODS['uniform'].config, str(tmp_path), (128, 96),
              (320, 240), 3, 0, str(tmp_path / 'w'))
    test = bench.load_config(*common)
    val = bench.load_config(*common, split='val')
    assert test.test_dataloader.dataset.ann_file.endswith('test.json')
    assert test.test_evaluator[0].ann_file.endswith('test.json')
    assert val.test_dataloader.dataset.ann_file.endswith('val.json')
    assert val.test_evaluator[0].ann_file.endswith('val.json')


def test_summary_mean_spread_and_goals(tools):
    bench = tools('synthetic_benchmark')

    def row(method, seed, ap_s, ap, zr_s):
        return dict(method=method, seed=seed, s_per_iter=1.0, iters=10,
                    metrics={
                        'coco/bbox_mAP': ap, 'coco/bbox_mAP_50': ap,
                        'coco/bbox_mAP_75': ap, 'coco/bbox_mAP_s': ap_s,
                        'coco/bbox_mAP_m': -1.0, 'zoom/ZR_s': zr_s,
                        'zoom/ZR_m': -1.0})

    rows = [row('uniform', 0, 0.10, 0.20, 1.0),
            row('uniform', 1, 0.12, 0.22, 1.0),
            row('uniform-matched', 0, 0.10, 0.21, 1.0),
            row('zoomdet', 0, 0.14, 0.20, 1.5),
            row('zoomdet', 1, 0.16, 0.24, 1.7)]
    summary = bench.summarize(rows, ['uniform', 'uniform-matched',
                                     'zoomdet'])
    assert summary['uniform']['AP_s']['mean'] == pytest.approx(11.0)
    assert summary['zoomdet']['AP_s']['std'] == pytest.approx(1.41421356)
    assert summary['zoomdet']['ZR_s']['min'] == 1.5
    assert summary['zoomdet']['AP_m']['mean'] == -1.0  # no such boxes
    goals = bench.goal_check(summary, dict(ratio=1.2,
                                           ratio_quartiles=[1.1, 1.2, 1.3]))
    # AP_s +5.0 over uniform-matched: met; AP +1.0: not; ZR_s 1.6: met;
    # no random-warp row: no line for it
    assert goals[0] == 'AP_s vs uniform-matched: +5.00 (goal >= +4.00): met'
    assert goals[1] == 'AP vs uniform-matched: +1.00 (goal >= +2.00): NOT met'
    assert not any('random-warp' in g for g in goals)
    assert 'ZR_s: 1.60 (goal >= 1.50): met' in goals
    assert goals[-1] == ('train-step ratio zoomdet / uniform: 1.200 (goal '
                         '<= 1.15): NOT met (paired quartiles 1.100 / '
                         '1.200 / 1.300)')


def test_train_compute_of_matched_and_test_only_rows(tools):
    bench = tools('synthetic_benchmark')
    methods = bench.METHODS
    # ZoomDet's step over each timed row's: saliency's step is 1.25x
    # ZoomDet's, uniform's 0.8x
    ratios = {'saliency': dict(ratio=0.8), 'uniform': dict(ratio=1.25),
              'fovea-lkde': dict(ratio=0.9)}
    iters = dict(zoomdet=600, saliency=600, uniform=600, **{
        'saliency-matched': 480, 'uniform-matched': 750, 'fovea-lkde': 600})

    def compute(method):
        return bench.train_compute(methods, method, iters.__getitem__,
                                   ratios)

    assert bench.timed_base(methods, 'saliency-matched') == 'saliency'
    assert bench.timed_base(methods, 'fovea-two-pass') == 'fovea-lkde'
    assert compute('zoomdet') == 1.0
    assert compute('saliency') == pytest.approx(1.25)
    assert compute('saliency-matched') == pytest.approx(1.0)
    assert compute('uniform-matched') == pytest.approx(1.0)
    # tested with fovea-lkde's weights: that row's training
    assert compute('fovea-two-pass') == pytest.approx(1 / 0.9)


def test_extra_row_needs_an_existing_config(tools, tmp_path):
    bench = tools('synthetic_benchmark')
    with pytest.raises(SystemExit, match='NAME=CONFIG'):
        bench.main(['--method', f'no-such-row={tmp_path / "missing.py"}'])
    with pytest.raises(SystemExit, match='unknown --methods'):
        bench.main(['--methods', 'no-such-row'])
