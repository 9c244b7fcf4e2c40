"""The benchmark's protocol as library code: configs, compute matching, the
summary and its goals (no training; the end-to-end runs are in
tests/test_tools/test_synthetic_benchmark.py)."""
import pytest

from zoomdet_mm.benchmark import (METHODS, BenchmarkOptions, goal_check,
                                  load_config, resolve_rows, row_config,
                                  row_iters, run_key, summarize, timed_base,
                                  train_compute)


def test_a_changed_setting_trains_again(tmp_path):
    cfgs = [load_config(METHODS['zoomdet'].config, str(tmp_path), (128, 96),
                        (320, 240), 3, 0, str(tmp_path / 'w'),
                        options=options)
            for options in ({}, {'model.data_preprocessor.downsample': 4.0})]
    keys = [run_key(c, {}) for c in cfgs]
    assert keys[0] != keys[1]
    assert run_key(cfgs[0], {}) == keys[0]
    assert run_key(cfgs[0], {'seed': 1}) != keys[0]


def test_val_split_is_for_choosing_test_for_reporting(tmp_path):
    common = (METHODS['uniform'].config, str(tmp_path), (128, 96),
              (320, 240), 3, 0, str(tmp_path / 'w'))
    test = load_config(*common)
    val = load_config(*common, split='val')
    assert test.test_dataloader.dataset.ann_file.endswith('test.json')
    assert test.test_evaluator[0].ann_file.endswith('test.json')
    assert val.test_dataloader.dataset.ann_file.endswith('val.json')
    assert val.test_evaluator[0].ann_file.endswith('val.json')


def test_row_config_scales_the_canvas_and_names_the_work_dir():
    options = BenchmarkOptions(canvas=(128, 96), frame_size=(320, 240))
    cfg = row_config(options, METHODS['uniform-hires'], 'uniform-hires', 2,
                     7)
    resize = [t for t in cfg.test_dataloader.dataset.pipeline
              if t['type'] == 'Resize']
    assert [tuple(t['scale']) for t in resize] == [(256, 192)]
    assert cfg.work_dir == 'outputs/benchmark/uniform-hires_seed2'
    assert cfg.train_cfg.max_iters == 7 and cfg.randomness.seed == 2


def test_matched_iterations_follow_the_measured_train_step_ratio():
    # ZoomDet's step measured 1.26x uniform's and 0.8x saliency's
    ratios = {'uniform': dict(ratio=1.26), 'saliency': dict(ratio=0.8)}
    assert row_iters(METHODS, 'uniform-matched', 600, ratios) == 756
    assert row_iters(METHODS, 'saliency-matched', 600, ratios) == 480
    assert row_iters(METHODS, 'uniform', 600, ratios) == 600
    assert row_iters(METHODS, 'zoomdet', 600, {}) == 600
    # at least one iteration, however cheap ZoomDet's step
    assert row_iters(METHODS, 'uniform-matched', 1,
                     {'uniform': dict(ratio=0.1)}) == 1


def test_train_compute_of_matched_and_test_only_rows():
    # ZoomDet's step over each timed row's: saliency's step is 1.25x
    # ZoomDet's, uniform's 0.8x
    ratios = {'saliency': dict(ratio=0.8), 'uniform': dict(ratio=1.25),
              'fovea-lkde': dict(ratio=0.9)}
    iters = dict(zoomdet=600, saliency=600, uniform=600, **{
        'saliency-matched': 480, 'uniform-matched': 750, 'fovea-lkde': 600})

    def compute(method):
        return train_compute(METHODS, method, iters.__getitem__, ratios)

    assert timed_base(METHODS, 'saliency-matched') == 'saliency'
    assert timed_base(METHODS, 'fovea-two-pass') == 'fovea-lkde'
    assert compute('zoomdet') == 1.0
    assert compute('saliency') == pytest.approx(1.25)
    assert compute('saliency-matched') == pytest.approx(1.0)
    assert compute('uniform-matched') == pytest.approx(1.0)
    # tested with fovea-lkde's weights: that row's training
    assert compute('fovea-two-pass') == pytest.approx(1 / 0.9)


def test_summary_mean_spread_and_goals():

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
    summary = summarize(rows, ['uniform', 'uniform-matched', 'zoomdet'])
    assert summary['uniform']['AP_s']['mean'] == pytest.approx(11.0)
    assert summary['zoomdet']['AP_s']['std'] == pytest.approx(1.41421356)
    assert summary['zoomdet']['ZR_s']['min'] == 1.5
    assert summary['zoomdet']['AP_m']['mean'] == -1.0  # no such boxes
    goals = goal_check(summary, dict(ratio=1.2,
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


def test_rows_resolve_extra_rows_and_name_the_fix(tmp_path):
    config = tmp_path / 'mine.py'
    config.write_text('')
    rows = resolve_rows(['uniform', 'mine'], [f'mine={config}'])
    assert rows['mine'].config == str(config) and 'zoomdet' in rows
    with pytest.raises(ValueError, match='NAME=CONFIG'):
        resolve_rows([], [f'no-such-row={tmp_path / "missing.py"}'])
    with pytest.raises(ValueError, match='unknown --methods'):
        resolve_rows(['no-such-row'])


def test_every_detector_has_the_rows_of_the_proxy_question(tmp_path):
    """uniform, uniform-matched, zoomdet and zoomdet-paper resolve to each
    detector's own config, which builds that detector."""
    for detector, model in (('fcos', 'FCOS'), ('faster-rcnn', 'FasterRCNN'),
                            ('retinanet', 'RetinaNet')):
        rows = resolve_rows(['uniform', 'uniform-matched', 'zoomdet',
                             'zoomdet-paper'], detector=detector)
        for name in ('uniform', 'zoomdet', 'zoomdet-paper'):
            cfg = load_config(rows[name].config, str(tmp_path), (128, 96),
                              (320, 240), 3, 0, str(tmp_path / 'w'))
            assert cfg.model.type == model, (detector, name)
        assert rows['uniform-matched'].config == rows['uniform'].config
        assert rows['uniform-matched'].iters == 'matched'


def test_a_row_a_detector_lacks_names_the_rows_it_has():
    with pytest.raises(ValueError, match=r"no config of \['saliency'\].*"
                       r"its rows are \[.*'zoomdet-paper'"):
        resolve_rows(['uniform', 'saliency'], detector='faster-rcnn')
    with pytest.raises(ValueError, match='unknown detector'):
        resolve_rows(['uniform'], detector='yolo')
