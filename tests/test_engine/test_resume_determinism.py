"""Training a ZoomDet detector through mmengine's Runner is repeatable on
one machine, and a run resumed from its checkpoint continues it exactly.

The README relies on both: a rerun of a config gives the same weights,
and ``--resume`` continues an interrupted run (the OffsetNet, which lives
in the data preprocessor, and its optimizer state included) as if it had
never stopped. The tiny RetinaNet trains for 10 iterations with a
checkpoint at 5, twice from scratch and once resumed from iteration 5.
"""
import os.path as osp
from typing import Dict, List

import torch
from mmengine.hooks import Hook
from mmengine.registry import HOOKS
from mmengine.runner import Runner
from zoom_helpers import zoomdet_cfg

import zoomdet_mm  # noqa: F401  (registers the plugin's modules)

OFFSET_PREFIX = 'data_preprocessor.zoom_generator.offset_net.'
MAX_ITERS, RESUME_AT = 10, 5


@HOOKS.register_module(force=True)
class _RecordLosses(Hook):
    """Keeps every training iteration's logged values (loss_zoom and the
    detection losses) on the class, by the iteration's number."""

    logs: Dict[str, Dict[int, Dict[str, float]]] = {}

    def __init__(self, run: str) -> None:
        self.run = run
        _RecordLosses.logs[run] = {}

    def after_train_iter(self, runner, batch_idx, data_batch=None,
                         outputs=None) -> None:
        _RecordLosses.logs[self.run][runner.iter + 1] = {
            k: float(v) for k, v in outputs.items()}


def train(tiny_coco: dict, work_dir: str, run: str,
          resume_from: str = None) -> Dict[str, torch.Tensor]:
    """The tiny ZoomDet RetinaNet trained to ``MAX_ITERS`` (checkpoints
    every ``RESUME_AT``), or resumed from ``resume_from``; its weights."""
    # the separable field: the free one, at this lr, folds by iteration 6
    # (every box unseen, zoom_ratio 0), a degenerate run to compare
    cfg = zoomdet_cfg('retinanet', tiny_coco, work_dir, field='separable',
                      offset_net=dict(type='OffsetNet', base_channels=16))
    cfg.train_cfg.update(max_iters=MAX_ITERS, val_begin=MAX_ITERS + 1,
                         val_interval=MAX_ITERS + 1)
    cfg.default_hooks.checkpoint.interval = RESUME_AT
    cfg.custom_hooks = cfg.custom_hooks + [dict(type='_RecordLosses',
                                                run=run)]
    if resume_from is not None:
        cfg.update(resume=True, load_from=resume_from)
    runner = Runner.from_cfg(cfg)
    runner.train()
    return {k: v.detach().clone()
            for k, v in runner.model.state_dict().items()}


def assert_same_weights(a: Dict[str, torch.Tensor],
                        b: Dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    different = [k for k in a if not torch.equal(a[k], b[k])]
    assert not different, different[:5]


def test_two_runs_are_bitwise_equal_and_a_resumed_run_continues(
        tiny_coco, tmp_path):
    first = train(tiny_coco, str(tmp_path / 'first'), 'first')
    logs = _RecordLosses.logs
    assert sorted(logs['first']) == list(range(1, MAX_ITERS + 1))
    # training moved the zoom: the runs could differ in the OffsetNet
    start = torch.load(osp.join(tmp_path, 'first', f'iter_{RESUME_AT}.pth'),
                       map_location='cpu')['state_dict']
    offsets = [k for k in first if k.startswith(OFFSET_PREFIX)]
    assert offsets and any(not torch.equal(first[k], start[k])
                           for k in offsets)
    assert any(first[k].abs().sum() > 0 for k in offsets
               if k.endswith('offset_conv.weight'))

    resumed = train(tiny_coco, str(tmp_path / 'resumed'), 'resumed',
                    resume_from=osp.join(tmp_path, 'first',
                                         f'iter_{RESUME_AT}.pth'))
    # it starts at iteration 6, and its losses are the uninterrupted run's
    assert sorted(logs['resumed']) == list(range(RESUME_AT + 1,
                                                 MAX_ITERS + 1))
    want: List[Dict[str, float]] = [logs['first'][i]
                                    for i in sorted(logs['resumed'])]
    assert [logs['resumed'][i] for i in sorted(logs['resumed'])] == want
    assert 'loss_zoom' in want[0] and want[-1]['zoom_ratio'] > 0.5
    assert_same_weights(resumed, first)

    # a second run from scratch: the same losses and weights, bitwise
    second = train(tiny_coco, str(tmp_path / 'second'), 'second')
    assert logs['second'] == logs['first']
    assert_same_weights(second, first)
