"""BoxWarpHook / attach through mmengine's Runner, mmdet's tools, DDP, TTA."""
import copy
import os
import os.path as osp
import socket
import subprocess
import sys

import mmdet
import pytest
import torch
import torch.multiprocessing as mp
from mmengine.runner import Runner
from zoom_helpers import build_detector, first_batch, zoomdet_cfg

import zoomdet_mm
from zoomdet_mm.engine import unwrap_detector

MMDET_TOOLS = osp.join(osp.dirname(mmdet.__file__), '.mim', 'tools')


@pytest.mark.parametrize(
    'kind', ['fcos', 'atss', 'cascade_rcnn', 'deformable_detr'])
def test_the_override_trains_and_predicts_other_detectors(kind, tiny_coco,
                                                          tmp_path):
    cfg = zoomdet_cfg(kind, tiny_coco, str(tmp_path))
    model = build_detector(cfg)
    zoomdet_mm.attach(model)
    optim = torch.optim.SGD(model.parameters(), lr=1e-3)
    model.train()
    data = model.data_preprocessor(first_batch(cfg, 'train'), True)
    losses = model(**data, mode='loss')
    assert torch.isfinite(losses['loss_zoom'])
    loss, _ = model.parse_losses(losses)
    loss.backward()
    optim.step()
    model.eval()
    with torch.no_grad():
        out = model.test_step(first_batch(cfg, 'test'))
    for s in out:
        b = s.pred_instances.bboxes
        # score_thr 0: boxes come out (whether they are in original
        # pixels is tests/test_engine/test_known_box_detector.py's job)
        assert len(b) > 0 and torch.isfinite(b).all()
        assert 'zoom_grid' not in s  # released after the unwarp
        assert tuple(s.img_shape) == tuple(s.zoom_source_meta['img_shape'])


def test_runner_checkpoint_is_tested_by_mmdet_tools_test(tiny_coco,
                                                         tmp_path):
    """2 iterations through the Runner write a checkpoint (with the offset
    network in it), which mmdet's own tools/test.py evaluates with
    CocoMetric through the config's custom_imports and BoxWarpHook."""
    work = str(tmp_path / 'work')
    cfg = zoomdet_cfg('faster_rcnn', tiny_coco, work)
    runner = Runner.from_cfg(copy.deepcopy(cfg))
    runner.train()
    ckpt = osp.join(work, 'iter_2.pth')
    state = torch.load(ckpt, map_location='cpu')['state_dict']
    assert any(k.startswith('data_preprocessor.zoom_generator.offset_net.')
               for k in state)
    cfg_file = str(tmp_path / 'zoomdet_tiny.py')
    cfg.dump(cfg_file)
    proc = subprocess.run(
        [sys.executable, osp.join(MMDET_TOOLS, 'test.py'), cfg_file, ckpt,
         '--work-dir', str(tmp_path / 'test')],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert 'coco/bbox_mAP' in proc.stdout + proc.stderr


def test_attach_is_idempotent_and_detach_restores_the_check(tiny_coco,
                                                            tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg)
    first, second = zoomdet_mm.attach(model), zoomdet_mm.attach(model)
    assert first.id == second.id and len(model._forward_hooks) == 1
    zoomdet_mm.detach(model)
    assert not model._forward_hooks
    with pytest.raises(RuntimeError, match='BoxWarpHook'):
        model.data_preprocessor(first_batch(cfg, 'test'), False)


def _tta_cfg(cfg):
    """mmdet's TTA recipe (its configs' tta_pipeline) on the tiny set: a
    0.8x resize (so that the canvas, 77 x 102, is not the original image,
    96 x 128, and the flip back needs the restored ori_shape), then the
    image flipped horizontally and as it is."""
    from tiny_configs import TEST_META_KEYS
    cfg = copy.deepcopy(cfg)
    cfg.test_dataloader.dataset.pipeline = [
        dict(type='LoadImageFromFile'),
        dict(type='TestTimeAug', transforms=[
            [dict(type='Resize', scale=(102, 77), keep_ratio=True)],
            [dict(type='RandomFlip', prob=1.0),
             dict(type='RandomFlip', prob=0.0)],
            [dict(type='LoadAnnotations', with_bbox=True)],
            [dict(type='PackDetInputs',
                  meta_keys=TEST_META_KEYS + ('flip', 'flip_direction'))]])]
    return cfg


def test_flip_tta_at_zero_offsets_is_the_plain_tta(tiny_coco, tmp_path):
    """mmdet's DetTTAModel with a flip pipeline around the ZoomDet detector
    (zero offsets: a fresh OffsetNet) gives the plain detector's TTA: each
    view's boxes come back to the original image through the hook before
    DetTTAModel flips them back and merges them. A failure means the hook
    does not run (or restores the wrong metainfo: ori_shape, flip) inside
    TTA."""
    from mmdet.models.test_time_augs import DetTTAModel
    from tiny_configs import tiny_detector_cfg
    from mmengine.config import ConfigDict
    tta_cfg = ConfigDict(nms=dict(type='nms', iou_threshold=0.5),
                         max_per_img=100)
    plain = build_detector(tiny_detector_cfg('retinanet', tiny_coco,
                                             str(tmp_path))).eval()
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    detector = build_detector(cfg).eval()
    detector.load_state_dict(plain.state_dict(), strict=False)
    zoom = DetTTAModel(module=detector, tta_cfg=tta_cfg)
    zoomdet_mm.attach(zoom)
    assert unwrap_detector(zoom) is detector
    assert detector.data_preprocessor.hook_attached
    batch = first_batch(_tta_cfg(cfg), 'test', batch_size=2)
    # views outermost: view 0 flipped, view 1 as it is, 2 images each
    assert [[s.flip for s in view] for view in batch['data_samples']] == [
        [True, True], [False, False]]
    assert tuple(batch['data_samples'][0][0].img_shape) == (77, 102)
    with torch.no_grad():
        want = DetTTAModel(module=plain, tta_cfg=tta_cfg).test_step(
            copy.deepcopy(batch))
        got = zoom.test_step(copy.deepcopy(batch))
        # one view alone: TTA changes the result, so the test sees it
        unflipped = plain.test_step({k: v[1] for k, v in batch.items()})
    assert not torch.equal(want[0].pred_instances.scores,
                           unflipped[0].pred_instances.scores[:100])
    for w, g in zip(want, got):
        assert tuple(g.ori_shape) == tuple(w.ori_shape)
        assert len(w.pred_instances) > 0
        torch.testing.assert_close(g.pred_instances.bboxes,
                                   w.pred_instances.bboxes, atol=1e-3,
                                   rtol=1e-4)
        torch.testing.assert_close(g.pred_instances.scores,
                                   w.pred_instances.scores, atol=1e-4,
                                   rtol=1e-4)
        assert torch.equal(g.pred_instances.labels, w.pred_instances.labels)


# ----------------------------------------------------------------------
# DDP: 2 CPU processes (gloo) give the losses of 1 process
# ----------------------------------------------------------------------
def _ddp_losses(rank: int, world: int, port: int, cfg_dict: dict,
                batch: dict, queue) -> None:
    import torch.distributed as dist
    from mmengine.config import Config
    from mmengine.model import MMDistributedDataParallel
    from mmengine.optim import OptimWrapper
    os.environ.update(MASTER_ADDR='127.0.0.1', MASTER_PORT=str(port))
    dist.init_process_group('gloo', rank=rank, world_size=world)
    cfg = Config(cfg_dict)
    model = build_detector(cfg)
    ddp = MMDistributedDataParallel(module=model)
    zoomdet_mm.attach(ddp)
    optim = OptimWrapper(torch.optim.SGD(ddp.parameters(), lr=0.0))
    log_vars = ddp.train_step(batch, optim)
    queue.put({k: float(v) for k, v in log_vars.items()})
    dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_ddp_two_processes_match_one(tiny_coco, tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg)
    zoomdet_mm.attach(model)
    from mmengine.optim import OptimWrapper
    optim = OptimWrapper(torch.optim.SGD(model.parameters(), lr=0.0))
    # every rank gets this same batch (a distributed sampler would shard)
    batch = first_batch(cfg, 'train')
    single = {k: float(v) for k, v in
              model.train_step(copy.deepcopy(batch), optim).items()}
    ctx = mp.get_context('spawn')
    queue = ctx.Queue()
    port = _free_port()
    procs = [ctx.Process(target=_ddp_losses,
                         args=(r, 2, port, cfg.to_dict(), batch, queue))
             for r in range(2)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=300) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert 'loss_zoom' in single
    for ranked in results:
        assert ranked.keys() == single.keys()
        for k, v in single.items():
            assert ranked[k] == pytest.approx(v, rel=1e-5, abs=1e-6), k
