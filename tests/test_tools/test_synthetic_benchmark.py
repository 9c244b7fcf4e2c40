"""The main job (tools/demo.py) and the benchmark behind it, at tiny sizes:
320 x 240 frames, a 128 x 96 canvas, a few iterations per method."""
import importlib
import json
import os.path as osp

import cv2
import pytest

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TINY = ['--num-train', '4', '--num-val', '2', '--frame-size', '320', '240',
        '--canvas', '128', '96', '--log-interval', '1',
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


def test_demo_trains_and_scores_both_rows_alike(demo_run):
    out, results = demo_run
    runs = {r['method']: r for r in results['runs']}
    assert list(runs) == ['uniform', 'zoomdet']
    for run in runs.values():
        assert run['seed'] == 0 and run['iters'] == 4
        assert 0.0 <= run['metrics']['coco/bbox_mAP_50'] <= 1.0
        assert run['s_per_iter'] > 0
        work_dir = out / f"{run['method']}_seed0"
        assert (work_dir / 'iter_4.pth').is_file()
    # the uniform resize is the identity zoom: exactly 1
    assert runs['uniform']['metrics']['zoom/ZR_s'] == 1.0
    assert runs['zoomdet']['metrics']['zoom/ZR_s'] > 0
    assert results['settings']['canvas'] == [128, 96]
    assert results['settings']['cfg_options'] == {
        'model.test_cfg.score_thr': 0.0}


def test_demo_writes_results_and_pictures(demo_run):
    out, results = demo_run
    on_disk = json.loads((out / 'results.json').read_text())
    assert on_disk['summary'].keys() == {'uniform', 'zoomdet'}
    table = (out / 'results.md').read_text()
    for column in ('AP', 'AP50', 'AP_s', 'AP_m', 'ZR_s', 'ZR_m', 's/iter'):
        assert f' {column} |' in table
    assert '| zoomdet | 0 |' in table
    (picture, ) = results['pictures']
    image = cv2.imread(picture)
    # GT, two models' predictions, canvas, magnification, offset field
    assert image is not None and image.shape[1] > 6 * 96


def test_summary_mean_spread_and_goals(tools):
    bench = tools('synthetic_benchmark')

    def row(method, seed, ap_s, ap, zr_s):
        return dict(method=method, seed=seed, s_per_iter=1.0, metrics={
            'coco/bbox_mAP': ap, 'coco/bbox_mAP_50': ap,
            'coco/bbox_mAP_s': ap_s, 'coco/bbox_mAP_m': -1.0,
            'zoom/ZR_s': zr_s, 'zoom/ZR_m': -1.0})

    rows = [row('uniform', 0, 0.10, 0.20, 1.0),
            row('uniform', 1, 0.12, 0.22, 1.0),
            row('zoomdet', 0, 0.14, 0.20, 1.5),
            row('zoomdet', 1, 0.16, 0.24, 1.7)]
    summary = bench.summarize(rows, ['uniform', 'zoomdet'])
    assert summary['uniform']['AP_s']['mean'] == pytest.approx(11.0)
    assert summary['zoomdet']['AP_s']['std'] == pytest.approx(1.41421356)
    assert summary['zoomdet']['ZR_s']['min'] == 1.5
    assert summary['zoomdet']['AP_m']['mean'] == -1.0  # no such boxes
    goals = bench.goal_check(summary)
    assert goals[0].startswith('AP_s gain +4.00') and goals[0].endswith('met')
    assert 'not met' not in ' '.join(goals)


def test_extra_row_needs_an_existing_config(tools, tmp_path):
    bench = tools('synthetic_benchmark')
    with pytest.raises(SystemExit, match='NAME=CONFIG'):
        bench.main(['--method', f'saliency={tmp_path / "missing.py"}'])
    with pytest.raises(SystemExit, match='unknown --methods'):
        bench.main(['--methods', 'saliency'])
