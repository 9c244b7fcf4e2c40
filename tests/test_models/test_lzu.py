"""LZUBackbone (Thavamani et al., CVPR 2023) and its grid plumbing.

The image is zoomed, the GT and the predictions stay in the uniform canvas
(``box_space='uniform'``), and ``LZUBackbone`` unzooms every feature level
by the grid's exact inverse. The grids reach it through the detector's
forward pre-hook installed by ``zoomdet_mm.attach``.
"""
import copy
import math
import os.path as osp

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from mmengine.hooks import Hook
from mmengine.runner import Runner, load_checkpoint
from zoom_helpers import (boxes_of, build_detector, first_batch,
                          losses_and_grads, predictions, zoomdet_cfg)

import zoomdet_mm
from mmdet.registry import MODELS
from tiny_configs import tiny_detector_cfg
from zoomdet_mm.engine.box_warp import feature_grids
from zoomdet_mm.models import LZUBackbone
from zoomdet_mm.models.backbones.lzu import infer_stride
from zoomdet_mm.structures import ZoomGrid, attraction

H, W = 96, 128


def not_zoom(name: str) -> bool:
    """The parameters the plain detector has too (not the zoom's)."""
    return not name.startswith('data_preprocessor')


@MODELS.register_module(force=True)
class _TestRampPyramid(nn.Module):
    """Stands in for a backbone: the image itself (stride 1) and its 4 x 4
    average pooling (stride 4)."""

    def forward(self, x):
        return x, F.avg_pool2d(x, 4)


def peaked_grid(cx: float, cy: float) -> ZoomGrid:
    """Recasens' attraction of a Gaussian saliency peak at source fraction
    ``(cx, cy)``: up to ~3.3x area magnification there, samples displaced
    by up to ~9 px, and source border strips the canvas does not show."""
    ys = torch.linspace(0, 1, 25)[:, None]
    xs = torch.linspace(0, 1, 33)[None]
    sal = 1 + 8 * torch.exp(-((xs - cx)**2 + (ys - cy)**2) / (2 * 0.08**2))
    return ZoomGrid.from_lattice(attraction(sal[None], 13.), (H, W), (H, W))


def ramp_images() -> torch.Tensor:
    """(1, 3, H, W): a constant, x and y at the pixel centres (a position
    error of the unzoom reads directly in pixels)."""
    yy, xx = torch.meshgrid(torch.arange(H) + 0.5, torch.arange(W) + 0.5,
                            indexing='ij')
    return torch.stack([torch.full((H, W), 3.0), xx, yy])[None]


def shown_interior(grid: ZoomGrid, stride: int, margin: int) -> torch.Tensor:
    """(H/s, W/s) bool: uniform cells whose source point the zoomed canvas
    shows (its exact inverse inside the canvas' pixel centres), ``margin``
    cells away from any it does not show. Elsewhere nothing can be
    unzoomed: the grid never sampled that part of the source."""
    hc, wc = H // stride, W // stride
    cy, cx = torch.meshgrid((torch.arange(hc) + 0.5) * stride,
                            (torch.arange(wc) + 0.5) * stride,
                            indexing='ij')
    z = grid.points_to_zoomed(0, torch.stack([cx, cy], -1).reshape(-1, 2),
                              mode='exact')
    shown = ((z[:, 0] >= 0.5) & (z[:, 0] <= W - 0.5) & (z[:, 1] >= 0.5)
             & (z[:, 1] <= H - 0.5)).reshape(1, 1, hc, wc).float()
    return (-F.max_pool2d(-shown, 2 * margin + 1, 1, margin))[0, 0] > 0.5


def test_unzooming_zoomed_ramps_gives_the_uniform_ramps():
    """Two images zoomed at different peaks, batched, through LZUBackbone
    (strides inferred): the 'features' are the zoomed images (stride 1)
    and their 4x4 average pools (stride 4); unzoomed, they are the uniform
    images (pools). Measured on the shown interior, step 8 (the default):
    a constant is exact (< 1e-5); the x / y ramps are off by at most
    0.44 px at stride 1 (0.04 px at step 2, where the lattice is finer:
    the inverse itself is exact) and 1.1 px at stride 4 (pooling a
    non-linear zoom averages a curved footprint), against 8.7 px without
    the unzoom. A wrong inverse (the forward map), swapped axes, a wrong
    stride or image i unzoomed with grid j's would be off by pixels."""
    grids = [peaked_grid(0.35, 0.6), peaked_grid(0.7, 0.3)]
    image = ramp_images()
    zoomed = torch.cat([g.warp(image) for g in grids])
    lzu = LZUBackbone(backbone=dict(type='_TestRampPyramid'))
    lzu.bind_grids([(zoomed, grids)])
    full, pooled = lzu(zoomed)
    assert lzu.level_strides((H, W), [full, pooled]) == [1.0, 4.0]
    fine = LZUBackbone(backbone=dict(type='_TestRampPyramid'), step=2.0,
                       strides=(1, 4))
    fine.bind_grids([(zoomed, grids)])
    full_fine, _ = fine(zoomed)
    want_pooled = F.avg_pool2d(image, 4)
    for i, grid in enumerate(grids):
        for got, want, stride, margin, tol in (
                (full, image, 1, 8, 0.6), (full_fine, image, 1, 2, 0.06),
                (pooled, want_pooled, 4, 2, 1.5)):
            err = (got[i] - want[0]).abs()
            assert err[0].max() < 1e-5  # the constant, everywhere
            mask = shown_interior(grid, stride, margin)
            assert mask.float().mean() > 0.6
            assert err[1:, mask].max() < tol, (i, stride, tol)
            # the zoom is not trivial: without the unzoom it is far off
            src = zoomed[i:i + 1] if stride == 1 else F.avg_pool2d(
                zoomed[i:i + 1], 4)
            assert (src[0] - want[0]).abs()[1:, mask].max() > 5


def test_uniform_grid_features_come_back_exactly_and_strides():
    grid = ZoomGrid.uniform([(H, W)] * 2, [(H, W)] * 2)
    feats = torch.randn(2, 5, 24, 32)
    lzu = LZUBackbone(backbone=dict(type='_TestRampPyramid'))
    lzu.bind_grids([(None, [grid[0], grid[1]])])
    for got, want in zip(lzu(feats), (feats, F.avg_pool2d(feats, 4))):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-4)
    assert infer_stride((96, 128), (24, 32)) == 4
    assert infer_stride((100, 100), (4, 4)) == 32  # ResNet's ceil
    assert infer_stride((800, 1344), (25, 42)) == 32
    with pytest.raises(ValueError, match=r'strides=\[4, 8, 16, 32\]'):
        infer_stride((96, 128), (24, 16))  # 4 vs 8
    with pytest.raises(ValueError, match=r'strides=\[4, 8, 16, 32\]'):
        infer_stride((96, 96), (17, 17))  # 96 / 8 = 12, not 17
    # multi-branch batches: each branch's grids go with its own inputs
    other = torch.randn(2, 5, 24, 32)
    shifted = ZoomGrid.from_offsets(torch.full((2, 2, 3, 4), 0.05),
                                    [(H, W)] * 2, [(H, W)] * 2)
    lzu.bind_grids([(feats, [grid[0], grid[1]]),
                    (other, [shifted[0], shifted[1]])])
    torch.testing.assert_close(lzu(feats)[0], feats, rtol=0, atol=1e-4)
    assert (lzu(other)[0] - other).abs().max() > 0.1
    with pytest.raises(RuntimeError, match='very tensor'):
        lzu(other.clone())  # which of the two branches of 2 images?
    lzu.unbind_grids()
    with pytest.raises(RuntimeError, match='no grids are bound'):
        lzu(feats)
    wrong = LZUBackbone(backbone=dict(type='_TestRampPyramid'), strides=[4])
    wrong.bind_grids([(None, [grid[0], grid[1]])])
    with pytest.raises(ValueError, match='one stride per'):
        wrong(feats)


# ----------------------------------------------------------------------
# detectors
# ----------------------------------------------------------------------
def lzu_cfg(kind, data, work_dir, **preprocessor):
    preprocessor.setdefault('box_transform', 'exact')
    cfg = zoomdet_cfg(kind, data, work_dir, box_space='uniform',
                      **preprocessor)
    cfg.model.backbone = dict(type='LZUBackbone',
                              backbone=cfg.model.backbone)
    return cfg


@pytest.mark.parametrize('kind', ['retinanet', 'faster_rcnn'])
def test_uniform_grid_is_the_plain_detector(kind, tiny_coco, tmp_path):
    """Zero offsets (a fresh OffsetFieldGenerator: uniform grid) and the
    plain detector's checkpoint (keys backbone.*, mapped by the
    LZUBackbone's load pre-hook): the same predictions, losses and
    gradients as the plain detector; with the preprocessor disabled the
    backbone passes its features through."""
    plain_cfg = tiny_detector_cfg(kind, tiny_coco, str(tmp_path))
    plain = build_detector(plain_cfg)
    lzu = build_detector(lzu_cfg(kind, tiny_coco, str(tmp_path)))
    assert any(k.startswith('backbone.backbone.') for k in lzu.state_dict())
    missing, unexpected = lzu.load_state_dict(plain.state_dict(),
                                              strict=False)
    assert not unexpected
    assert missing and all(k.startswith('data_preprocessor.')
                           for k in missing)
    zoomdet_mm.attach(lzu)
    lzu_backbone = lzu.backbone
    plain.eval(), lzu.eval()
    batch = first_batch(plain_cfg, 'test', batch_size=2)
    with torch.no_grad():
        want = predictions(plain.test_step(copy.deepcopy(batch)))
        got_samples = lzu.test_step(copy.deepcopy(batch))
    assert not lzu_backbone.grids_bound  # released after the forward
    assert all('zoom_feature_grid' not in s and 'zoom_grid' not in s
               for s in got_samples)
    assert sum(len(w[0]) for w in want) > 0
    for (wb, ws, wl), (gb, gs, gl) in zip(want, predictions(got_samples)):
        torch.testing.assert_close(gb, wb, atol=1e-3, rtol=1e-4)
        torch.testing.assert_close(gs, ws, atol=1e-4, rtol=1e-4)
        assert torch.equal(gl, wl)

    plain.train(), lzu.train()
    batch = first_batch(plain_cfg, 'train')
    want, want_grads, _ = losses_and_grads(plain, batch, not_zoom)
    got, got_grads, _ = losses_and_grads(lzu, batch, not_zoom)
    assert got.keys() == want.keys() and len(want) >= 2
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5,
                                   atol=1e-6, msg=key)
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        torch.testing.assert_close(got_grads[name], want_grads[name],
                                   rtol=1e-4, atol=1e-6, msg=name)

    lzu.data_preprocessor.enabled = False  # the plain preprocessor
    got, _, data = losses_and_grads(lzu, batch, not_zoom)
    assert 'zoom_feature_grid' not in data['data_samples'][0]
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5,
                                   atol=1e-6, msg=key)


def nonuniform(model) -> nn.Module:
    net = model.data_preprocessor.zoom_generator.offset_net
    torch.manual_seed(1)
    nn.init.normal_(net.offset_conv.weight, std=0.05)
    return net


def test_gt_stays_uniform_while_the_image_zooms(tiny_coco, tmp_path):
    """A non-uniform grid: the canvas differs from the plain detector's,
    the GT boxes do not (and each sample's zoom_grid is the uniform one,
    its zoom_feature_grid the real zoom). The detection loss alone trains
    the offset network, through the unzoomed features, the backbone and
    the warped image (detection_grad=True)."""
    plain_cfg = tiny_detector_cfg('retinanet', tiny_coco, str(tmp_path))
    plain = build_detector(plain_cfg).train()
    lzu = build_detector(lzu_cfg('retinanet', tiny_coco,
                                 str(tmp_path))).train()
    net = nonuniform(lzu)
    zoomdet_mm.attach(lzu)
    batch = first_batch(plain_cfg, 'train')
    want = plain.data_preprocessor(copy.deepcopy(batch), True)
    got = lzu.data_preprocessor(copy.deepcopy(batch), True)
    assert got['inputs'].shape == want['inputs'].shape
    assert (got['inputs'] - want['inputs']).abs().max() > 0.5
    for g, w in zip(got['data_samples'], want['data_samples']):
        torch.testing.assert_close(boxes_of(g.gt_instances),
                                   boxes_of(w.gt_instances), rtol=0,
                                   atol=1e-4)
        assert tuple(g.img_shape) == tuple(w.img_shape)
        uniform = ZoomGrid.uniform(g.zoom_grid.src_shapes,
                                   g.zoom_grid.out_shapes)
        torch.testing.assert_close(g.zoom_grid.grid, uniform.grid)
        shift = (g.zoom_feature_grid.grid - uniform.grid).abs().max()
        assert shift > 1.0, shift
    # the backbone's levels (ResNet strides 4..32, inferred) are each
    # image's unzoomed by its own zoom_feature_grid
    x = got['inputs']
    with torch.no_grad(), feature_grids(lzu, x, got['data_samples']):
        unzoomed = lzu.backbone(x)
        raw = lzu.backbone.backbone(x)
    assert len(unzoomed) == 4
    for u, r, stride in zip(unzoomed, raw, (4, 8, 16, 32)):
        assert (u - r).abs().max() > 1e-2
        for i, s in enumerate(got['data_samples']):
            torch.testing.assert_close(
                u[i:i + 1], s.zoom_feature_grid.unzoom_features(
                    r[i:i + 1], stride))
    losses = lzu(**got, mode='loss')
    assert torch.isfinite(losses['loss_zoom'])
    detection = sum(v.sum() if isinstance(v, torch.Tensor) else sum(v)
                    for k, v in losses.items()
                    if 'loss' in k and k != 'loss_zoom')
    detection.backward()
    for module in (net, lzu.backbone.backbone):
        grads = [p.grad for p in module.parameters() if p.requires_grad]
        assert all(g is not None for g in grads)
        assert sum(float(g.abs().sum()) for g in grads) > 0


class _NonUniformStart(Hook):
    """After the runner's init_weights (which zeroes the offset conv): a
    non-uniform zoom; records the start weights and the step losses."""

    def before_train(self, runner) -> None:
        model = runner.model
        self.net = nonuniform(model)
        self.conv = self.net.offset_conv.weight.detach().clone()
        self.backbone = [p.detach().clone()
                         for p in model.backbone.backbone.parameters()]
        self.losses = []

    def after_train_iter(self, runner, batch_idx, data_batch=None,
                         outputs=None) -> None:
        self.losses.append({k: float(v.detach())
                            for k, v in outputs.items()})


def test_runner_trains_the_zoom_and_the_backbone(tiny_coco, tmp_path):
    """Two iterations of mmengine's Runner (BoxWarpHook from the config)
    with box_space='uniform', LZUBackbone and a non-uniform zoom: finite
    losses, the offset network and the backbone updated, the checkpoint's
    backbone keys under backbone.backbone."""
    cfg = lzu_cfg('retinanet', tiny_coco, str(tmp_path / 'work'))
    runner = Runner.from_cfg(cfg)
    start = _NonUniformStart()
    runner.register_hook(start)
    runner.train()
    assert len(start.losses) == 2
    for step in start.losses:
        assert all(math.isfinite(v) for v in step.values())
        assert 'loss_zoom' in step and step['loss'] > 0
    assert not torch.equal(start.net.offset_conv.weight, start.conv)
    now = list(runner.model.backbone.backbone.parameters())
    assert any(not torch.equal(p, q) for p, q in zip(now, start.backbone))
    assert not runner.model.backbone.grids_bound
    state = torch.load(osp.join(cfg.work_dir, 'iter_2.pth'),
                       map_location='cpu')['state_dict']
    assert any(k.startswith('backbone.backbone.conv1.') for k in state)


# ----------------------------------------------------------------------
# errors and the hooks' lifetime
# ----------------------------------------------------------------------
def test_errors_name_the_fix_and_detach_removes_the_pre_hook(tiny_coco,
                                                            tmp_path):
    # box_space='uniform' around a plain backbone
    bare = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                       box_space='uniform')
    with pytest.raises(RuntimeError, match="backbone=dict\\(type='LZU"):
        zoomdet_mm.attach(build_detector(bare))

    cfg = lzu_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg).eval()
    first, second = zoomdet_mm.attach(model), zoomdet_mm.attach(model)
    assert first.id == second.id
    assert len(model._forward_hooks) == 1
    assert len(model._forward_pre_hooks) == 1
    batch = first_batch(cfg, 'test', batch_size=2)
    data = model.data_preprocessor(copy.deepcopy(batch), False)

    # a call that bypasses the hooks: no grids bound
    with pytest.raises(RuntimeError, match=r"box_space='uniform'\) and the "
                       r'BoxWarpHook / zoomdet_mm.attach'):
        model.extract_feat(data['inputs'])
    # ... unless the caller binds them
    with torch.no_grad():
        with feature_grids(model, data['inputs'], data['data_samples']):
            held = model.extract_feat(data['inputs'])
            levels = model.backbone(data['inputs'])
        hooked = model(data['inputs'], data['data_samples'], mode='tensor')
    assert not model.backbone.grids_bound
    assert torch.isfinite(held[0]).all() and len(hooked) == 2

    # a multi-branch batch (mmdet's semi-supervised detectors), held
    samples = data['data_samples']
    first, second = data['inputs'][:1], data['inputs'][1:]
    with torch.no_grad(), feature_grids(
            model, dict(a=first, b=second), dict(a=samples[:1],
                                                 b=samples[1:])):
        branch = model.backbone(second)
    for u, h in zip(branch, levels):
        torch.testing.assert_close(u, h[1:], rtol=1e-4, atol=1e-5)

    # grids of another batch size
    with pytest.raises(RuntimeError, match='LZUBackbone: 1 zoom grids are '
                       'bound but it runs on a batch of 2'):
        model(data['inputs'], data['data_samples'][:1], mode='tensor')
    assert not model.backbone.grids_bound  # unbound although it raised

    # samples that skipped the preprocessor
    plain = copy.deepcopy(data['data_samples'])
    for s in plain:
        del s.zoom_feature_grid
    with pytest.raises(RuntimeError, match='carry no zoom_feature_grid'):
        model(data['inputs'], plain, mode='tensor')

    # the box space switched after attach: the pre-hook checks again
    model.backbone = model.backbone.backbone
    with pytest.raises(RuntimeError, match='wrap the backbone'):
        model(data['inputs'], data['data_samples'], mode='tensor')

    model = build_detector(cfg).eval()
    zoomdet_mm.attach(model)
    zoomdet_mm.detach(model)
    assert not model._forward_hooks and not model._forward_pre_hooks
    # re-attached, one of each again
    zoomdet_mm.attach(model)
    assert len(model._forward_hooks) == len(model._forward_pre_hooks) == 1


def test_checkpoints_init_cfg_and_train_mode(tmp_path):
    """The inner backbone's init_cfg (a pretrained file) loads; train()
    keeps its norm_eval and frozen stages; a bare backbone checkpoint, a
    plain detector's keys and the wrapper's own keys all load."""
    resnet = dict(type='ResNet', depth=18, base_channels=8, stem_channels=8,
                  out_indices=(0, 1, 2, 3), frozen_stages=1, norm_eval=True)
    torch.manual_seed(3)
    source = MODELS.build(dict(resnet, frozen_stages=-1, norm_eval=False))
    ckpt = str(tmp_path / 'resnet.pth')
    torch.save(source.state_dict(), ckpt)

    torch.manual_seed(4)
    lzu = MODELS.build(dict(type='LZUBackbone', backbone=dict(
        resnet, init_cfg=dict(type='Pretrained', checkpoint=ckpt))))
    want = source.state_dict()
    assert not torch.equal(lzu.backbone.conv1.weight, want['conv1.weight'])
    lzu.init_weights()
    for k, v in lzu.backbone.state_dict().items():
        assert torch.equal(v, want[k]), k

    lzu.train()
    assert lzu.training and lzu.backbone.training
    assert all(not m.training for m in lzu.modules()
               if isinstance(m, nn.BatchNorm2d))  # norm_eval
    assert not any(p.requires_grad for p in lzu.backbone.layer1.parameters())
    assert all(p.requires_grad for p in lzu.backbone.layer2.parameters())

    other = MODELS.build(dict(type='LZUBackbone', backbone=resnet))
    other.load_state_dict(source.state_dict())  # bare keys, strict
    assert torch.equal(other.backbone.conv1.weight, want['conv1.weight'])
    other.load_state_dict(lzu.state_dict())  # its own keys, strict
    # a detector checkpoint without the inner prefix, through mmengine
    holder = nn.Module()
    holder.backbone = MODELS.build(dict(type='LZUBackbone',
                                        backbone=resnet))
    detector_ckpt = str(tmp_path / 'detector.pth')
    torch.save({'state_dict': {'backbone.' + k: v for k, v in
                               source.state_dict().items()}}, detector_ckpt)
    load_checkpoint(holder, detector_ckpt, strict=True)
    for k, v in holder.backbone.backbone.state_dict().items():
        assert torch.equal(v, want[k]), k
    with pytest.raises(RuntimeError, match='Unexpected key.*conv9'):
        other.load_state_dict(dict(source.state_dict(),
                                   **{'conv9.weight': torch.zeros(1)}))


def test_flops_count_lzu_and_zoomed_detectors(tiny_coco, tmp_path):
    """count_flops traces model(inputs): LZU's backbone needs its grids
    held around it; a ZoomDet (zoomed-box) detector has nothing to hold
    and counts as before. The counter does not see grid_sample, so LZU
    counts the same detector but for the unzoom's small bookkeeping
    (0.03 % here)."""
    from zoomdet_mm.apis import count_flops
    counts = {}
    for name, cfg in (('lzu', lzu_cfg('retinanet', tiny_coco,
                                      str(tmp_path))),
                      ('zoomed', zoomdet_cfg('retinanet', tiny_coco,
                                             str(tmp_path),
                                             box_transform='exact'))):
        model = build_detector(cfg).eval()
        zoomdet_mm.attach(model)
        with torch.no_grad():
            counts[name] = count_flops(model, first_batch(cfg, 'test',
                                                          batch_size=1))
        assert not any(b.grids_bound for b in model.modules()
                       if isinstance(b, LZUBackbone))
    lzu, zoomed = counts['lzu']['flops'], counts['zoomed']['flops']
    assert zoomed > 0 and abs(lzu - zoomed) / zoomed < 1e-3
    assert counts['lzu']['params'] == counts['zoomed']['params']
