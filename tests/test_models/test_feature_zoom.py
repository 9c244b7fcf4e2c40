"""ZoomDet-rb: FeatureZoomBackbone predicts the offsets from one of its own
feature levels and zooms every level; the preprocessor
(``zoom_on='features'``) leaves the image uniform and the GT in source
pixels until the backbone hands the grid back (``place_zoom``)."""
import copy
import math
import os.path as osp

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from mmengine.hooks import Hook
from mmengine.runner import Runner
from zoom_helpers import (boxes_of, build_detector, first_batch,
                          losses_and_grads, predictions, zoomdet_cfg)

import zoomdet_mm
from mmdet.registry import MODELS
from tiny_configs import tiny_detector_cfg
from zoomdet_mm.engine.box_warp import feature_grids
from zoomdet_mm.models import FeatureZoomBackbone
from zoomdet_mm.models.backbones.feature_zoom import conv_by_taps
from zoomdet_mm.structures import ZoomGrid

C3 = 16  # channels of the tiny ResNet-18's second stage (stride 8)


def not_zoom(name: str) -> bool:
    """The parameters the plain detector has too (not the zoom's)."""
    return 'zoom_generator' not in name


def rb_cfg(kind, data, work_dir, **preprocessor):
    cfg = zoomdet_cfg(kind, data, work_dir, zoom_on='features',
                      **preprocessor)
    cfg.model.backbone = dict(type='FeatureZoomBackbone', in_channels=C3,
                              offset_level=1, backbone=cfg.model.backbone)
    return cfg


def offset_conv(model) -> nn.Conv2d:
    return model.backbone.zoom_generator.offset_net.conv


def nonuniform(model, std: float = 0.05) -> nn.Conv2d:
    conv = offset_conv(model)
    torch.manual_seed(1)
    nn.init.normal_(conv.weight, std=std)
    return conv


@pytest.mark.parametrize('kind', ['retinanet', 'faster_rcnn'])
def test_zero_offsets_are_the_plain_detector(kind, tiny_coco, tmp_path):
    """A fresh FeatureZoomBackbone (zero offset convolution) built with the
    plain detector's seed, whose checkpoint it loads (keys backbone.*): the
    same predictions, losses and gradients; only the offset convolution is
    new (2 x 16 x 3 x 3 + 2 parameters)."""
    plain_cfg = tiny_detector_cfg(kind, tiny_coco, str(tmp_path))
    plain = build_detector(plain_cfg)
    rb = build_detector(rb_cfg(kind, tiny_coco, str(tmp_path)))
    # the convolution is drawn from the zoom's own stream: the neck and
    # the heads start as the plain detector's without any loading
    for name, p in plain.named_parameters():
        if not name.startswith('backbone.'):
            assert torch.equal(p, rb.get_parameter(name)), name
    extra = (sum(p.numel() for p in rb.parameters())
             - sum(p.numel() for p in plain.parameters()))
    assert extra == 2 * C3 * 9 + 2
    missing, unexpected = rb.load_state_dict(plain.state_dict(),
                                             strict=False)
    assert not unexpected
    assert sorted(missing) == ['backbone.zoom_generator.offset_net.conv.bias',
                               'backbone.zoom_generator.offset_net.conv.'
                               'weight']
    assert not offset_conv(rb).weight.any()
    zoomdet_mm.attach(rb)
    plain.eval(), rb.eval()
    batch = first_batch(plain_cfg, 'test', batch_size=2)
    with torch.no_grad():
        want = predictions(plain.test_step(copy.deepcopy(batch)))
        got_samples = rb.test_step(copy.deepcopy(batch))
    assert not rb.backbone.grids_bound  # released after the forward
    assert all('zoom_grid' not in s for s in got_samples)
    assert sum(len(w[0]) for w in want) > 0
    for (wb, ws, wl), (gb, gs, gl) in zip(want, predictions(got_samples)):
        torch.testing.assert_close(gb, wb, atol=1e-3, rtol=1e-4)
        torch.testing.assert_close(gs, ws, atol=1e-4, rtol=1e-4)
        assert torch.equal(gl, wl)

    plain.train(), rb.train()
    batch = first_batch(plain_cfg, 'train')
    want, want_grads, _ = losses_and_grads(plain, batch, not_zoom)
    got, got_grads, data = losses_and_grads(rb, batch, not_zoom)
    assert got.keys() == want.keys() and len(want) >= 2
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5,
                                   atol=1e-6, msg=key)
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        torch.testing.assert_close(got_grads[name], want_grads[name],
                                   rtol=1e-4, atol=1e-6, msg=name)
    # the zoom loss (and the detection loss) reach the zero convolution
    assert offset_conv(rb).weight.grad.abs().sum() > 0

    rb.data_preprocessor.enabled = False  # the plain preprocessor
    got, _, data = losses_and_grads(rb, batch, not_zoom)
    assert 'zoom_grid' not in data['data_samples'][0]
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5,
                                   atol=1e-6, msg=key)


def test_gt_and_features_move_with_the_grid(tiny_coco, tmp_path):
    """A non-uniform offset convolution: the image stays the plain
    detector's uniform canvas; after the backbone ran, every sample's GT
    is its source GT moved by its zoom_grid, every returned level is the
    inner backbone's zoomed by that grid at its stride, and both the
    detection loss (through the sampling positions) and the zoom loss
    train the convolution."""
    plain_cfg = tiny_detector_cfg('retinanet', tiny_coco, str(tmp_path))
    plain = build_detector(plain_cfg).train()
    rb = build_detector(rb_cfg('retinanet', tiny_coco,
                               str(tmp_path))).train()
    conv = nonuniform(rb)
    zoomdet_mm.attach(rb)
    batch = first_batch(plain_cfg, 'train')
    want = plain.data_preprocessor(copy.deepcopy(batch), True)
    got = rb.data_preprocessor(copy.deepcopy(batch), True)
    torch.testing.assert_close(got['inputs'], want['inputs'])
    source_gt = [boxes_of(s.gt_instances).clone()
                 for s in got['data_samples']]
    for s, w in zip(got['data_samples'], want['data_samples']):
        assert 'zoom_grid' not in s  # made by the backbone
        torch.testing.assert_close(boxes_of(s.gt_instances),
                                   boxes_of(w.gt_instances))
    x, samples = got['inputs'], got['data_samples']
    losses = rb(x, samples, mode='loss')
    assert not rb.backbone.grids_bound
    for s, gt in zip(samples, source_gt):
        grid: ZoomGrid = s.zoom_grid
        shift = (grid.grid - ZoomGrid.uniform(
            grid.src_shapes, grid.out_shapes).grid).abs().max()
        assert shift > 1.0, shift
        moved = grid.to_zoomed([gt])[0]
        kept = boxes_of(s.gt_instances)
        if 'ignored_instances' in s:
            kept = torch.cat([kept, boxes_of(s.ignored_instances)])
        assert len(kept) == len(gt)
        assert s.zoom_unseen == len(gt) - len(s.gt_instances)
        torch.testing.assert_close(kept.sort(dim=0).values,
                                   moved.sort(dim=0).values)
    # the levels: the inner backbone's, zoomed by the very grids that
    # moved the GT (each sample's one-image zoom_grid, padded to the batch;
    # compared on the cells whose centres lie inside its valid canvas)
    with torch.no_grad(), feature_grids(rb, x, copy.deepcopy(samples)):
        zoomed = rb.backbone(x)
        raw = rb.backbone.backbone(x)
    pad_h, pad_w = x.shape[-2:]
    for z, r, stride in zip(zoomed, raw, (4, 8, 16, 32)):
        assert (z - r).abs().max() > 1e-2
        for i, s in enumerate(samples):
            g = s.zoom_grid
            (h, w), (gh, gw) = g.out_shapes[0], g.grid.shape[1:3]
            padded = torch.nn.functional.pad(
                g.grid.permute(0, 3, 1, 2), (0, pad_w - gw, 0, pad_h - gh),
                mode='replicate').permute(0, 2, 3, 1)
            ref = ZoomGrid(padded, g.src_shapes, g.out_shapes).zoom_features(
                r[i:i + 1], stride)[0]
            rows = int((h - 1) / stride - 0.5) + 1
            cols = int((w - 1) / stride - 0.5) + 1
            assert rows >= 1 and cols >= 1
            torch.testing.assert_close(z[i, :, :rows, :cols],
                                       ref[:, :rows, :cols], rtol=1e-4,
                                       atol=1e-5)
    assert torch.isfinite(losses['loss_zoom'])
    detection = sum(v.sum() if isinstance(v, torch.Tensor) else sum(v)
                    for k, v in losses.items()
                    if 'loss' in k and k != 'loss_zoom')
    detection.backward(retain_graph=True)
    assert conv.weight.grad.abs().sum() > 0
    conv.weight.grad = None
    losses['loss_zoom'].backward()
    assert conv.weight.grad.abs().sum() > 0

    # detection_grad=False: the detection loss no longer reaches it
    rb.data_preprocessor.detection_grad = False
    data = rb.data_preprocessor(copy.deepcopy(batch), True)
    losses = rb(**data, mode='loss')
    conv.weight.grad = None
    sum(v.sum() if isinstance(v, torch.Tensor) else sum(v)
        for k, v in losses.items()
        if 'loss' in k and k != 'loss_zoom').backward()
    assert conv.weight.grad is None or not conv.weight.grad.any()


class _NonUniformStart(Hook):
    """After the runner's init_weights (which zeroes the offset conv): a
    non-uniform zoom; records the start weights and the step losses."""

    def before_train(self, runner) -> None:
        self.conv = nonuniform(runner.model)
        self.start = self.conv.weight.detach().clone()
        self.losses = []

    def after_train_iter(self, runner, batch_idx, data_batch=None,
                         outputs=None) -> None:
        self.losses.append({k: float(v.detach())
                            for k, v in outputs.items()})


def test_runner_trains_and_tests_zoomdet_rb(tiny_coco, tmp_path):
    """mmengine's Runner (BoxWarpHook from the config): two iterations
    with finite losses and loss_zoom, the offset convolution updated, the
    checkpoint's keys, then a test loop whose predictions come back in
    original pixels (COCO metrics computed)."""
    cfg = rb_cfg('faster_rcnn', tiny_coco, str(tmp_path / 'work'))
    runner = Runner.from_cfg(cfg)
    start = _NonUniformStart()
    runner.register_hook(start)
    runner.train()
    assert len(start.losses) == 2
    for step in start.losses:
        assert all(math.isfinite(v) for v in step.values())
        assert 'loss_zoom' in step and step['loss'] > 0
    assert not torch.equal(start.conv.weight, start.start)
    assert not runner.model.backbone.grids_bound
    state = torch.load(osp.join(cfg.work_dir, 'iter_2.pth'),
                       map_location='cpu')['state_dict']
    assert 'backbone.zoom_generator.offset_net.conv.weight' in state
    assert any(k.startswith('backbone.backbone.conv1.') for k in state)
    metrics = runner.test()
    assert 'coco/bbox_mAP' in metrics


def test_errors_name_the_fix(tiny_coco, tmp_path):
    # zoom_on='features' around a plain backbone
    bare = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                       zoom_on='features')
    with pytest.raises(RuntimeError, match="type='FeatureZoomBackbone'"):
        zoomdet_mm.attach(build_detector(bare))
    # a FeatureZoomBackbone under an image zoom would zoom twice
    twice = rb_cfg('retinanet', tiny_coco, str(tmp_path))
    twice.model.data_preprocessor.zoom_on = 'image'
    with pytest.raises(RuntimeError, match="zoom_on='features'"):
        zoomdet_mm.attach(build_detector(twice))
    # the image zoom's generator arguments with zoom_on='features'
    for extra in (dict(offset_net=dict(type='OffsetNet')),
                  dict(zoom_generator=dict(type='SaliencyGenerator'))):
        with pytest.raises(ValueError, match='set them to None'):
            MODELS.build(dict(type='ZoomDetDataPreprocessor',
                              zoom_on='features', **extra))
    with pytest.raises(ValueError, match="box_space='zoomed'"):
        MODELS.build(dict(type='ZoomDetDataPreprocessor', zoom_on='features',
                          box_space='uniform'))
    with pytest.raises(ValueError, match="zoom_on must be 'image' or"):
        MODELS.build(dict(type='ZoomDetDataPreprocessor', zoom_on='pixels'))
    with pytest.raises(ValueError, match='kernel_size must be odd'):
        MODELS.build(dict(type='FeatureOffsets', in_channels=4,
                          kernel_size=2))

    cfg = rb_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg).eval()
    zoomdet_mm.attach(model)
    batch = first_batch(cfg, 'test', batch_size=2)
    data = model.data_preprocessor(copy.deepcopy(batch), False)
    # a call that bypasses the hooks: nothing bound
    with pytest.raises(RuntimeError, match="zoom_on='features'\\) and the "
                       'BoxWarpHook'):
        model.extract_feat(data['inputs'])
    # ... unless the caller binds it
    with torch.no_grad():
        with feature_grids(model, data['inputs'], data['data_samples']):
            held = model.extract_feat(data['inputs'])
        hooked = model(data['inputs'], data['data_samples'], mode='tensor')
    assert not model.backbone.grids_bound
    assert torch.isfinite(held[0]).all() and len(hooked) == 2
    # an offset level the backbone does not return
    model.backbone.offset_level = 7
    with pytest.raises(ValueError, match='offset_level=7'):
        model(data['inputs'], data['data_samples'], mode='tensor')
    assert not model.backbone.grids_bound  # unbound although it raised

    # samples that skipped the preprocessor
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    plain = first_batch(tiny_detector_cfg('retinanet', tiny_coco,
                                          str(tmp_path)), 'train')
    data = model.data_preprocessor(copy.deepcopy(plain), True)
    skipped = copy.deepcopy(data['data_samples'])
    for s in skipped:
        del s.zoom_source_meta
    with pytest.raises(RuntimeError, match='did not come from '
                       "ZoomDetDataPreprocessor\\(zoom_on='features'\\)"):
        model(data['inputs'], skipped, mode='loss')
    # a second training forward on the same samples would move the GT twice
    model(**data, mode='loss')
    with pytest.raises(RuntimeError, match='zoom_grid already placed'):
        model(**data, mode='loss')


def test_flops_and_params_of_zoomdet_rb(tiny_coco, tmp_path):
    """count_flops holds the request around the traced model(inputs): the
    offset convolution is the only extra parameter; the FLOPs add that
    convolution and the levels' resampling (which the counter cannot see:
    count_flops adds it)."""
    from zoomdet_mm.apis import count_flops
    counts = {}
    for name, cfg in (('rb', rb_cfg('retinanet', tiny_coco, str(tmp_path))),
                      ('plain', tiny_detector_cfg('retinanet', tiny_coco,
                                                  str(tmp_path)))):
        model = build_detector(cfg).eval()
        if name == 'rb':
            zoomdet_mm.attach(model)
        with torch.no_grad():
            counts[name] = count_flops(model, first_batch(cfg, 'test',
                                                          batch_size=1))
        assert not any(b.grids_bound for b in model.modules()
                       if isinstance(b, FeatureZoomBackbone))
    assert counts['rb']['params'] - counts['plain']['params'] == \
        2 * C3 * 9 + 2
    # the 96 x 128 canvas: the convolution on C3 (12 x 16 cells) and the
    # resampling of the four levels, at least (the tracer also counts the
    # grid's construction); a few per cent of this 16 MFLOP toy
    conv = 2 * C3 * 9 * 12 * 16
    resample = 4 * (8 * 24 * 32 + 16 * 12 * 16 + 32 * 6 * 8 + 64 * 3 * 4)
    extra = counts['rb']['flops'] - counts['plain']['flops']
    assert conv + resample <= extra < 0.03 * counts['plain']['flops']


def test_backbone_offset_grad_false_keeps_the_zoom_loss_out_of_the_backbone(
        tiny_coco, tmp_path):
    """backbone_offset_grad=False: the zoom loss trains the offset
    convolution only; with it (the default) the loss reaches the backbone's
    stages up to the offset level through the convolution."""
    for through in (True, False):
        rb_model = rb_cfg('retinanet', tiny_coco, str(tmp_path))
        rb_model.model.backbone.backbone_offset_grad = through
        model = build_detector(rb_model).train()
        conv = nonuniform(model)
        zoomdet_mm.attach(model)
        batch = first_batch(rb_model, 'train')
        data = model.data_preprocessor(copy.deepcopy(batch), True)
        losses = model(**data, mode='loss')
        losses['loss_zoom'].backward()
        assert conv.weight.grad.abs().sum() > 0
        # (the shortcut: mmdet zero-initialises the residual branches' last
        # norm, which stops their gradient at the start)
        stage = model.backbone.backbone.layer2[0].downsample[0].weight.grad
        if through:
            assert stage is not None and stage.abs().sum() > 0
        else:
            assert stage is None or not stage.any()


@pytest.mark.parametrize('kernel', [1, 3, 5])
@pytest.mark.parametrize('batch', [1, 2])
def test_conv_by_taps_is_the_convolution(kernel, batch):
    """The offset head's convolution, on a contiguous level and on a view of
    a padded one (what the generator hands it in eval), equals F.conv2d,
    values and gradients (in float64: to rounding)."""
    gen = torch.Generator().manual_seed(kernel * 10 + batch)
    padded = torch.randn(batch, 6, 9, 12, generator=gen,
                         dtype=torch.float64)
    weight = torch.randn(2, 6, kernel, kernel, generator=gen,
                         dtype=torch.float64)
    bias = torch.randn(2, generator=gen, dtype=torch.float64)
    for x in (padded, padded[:, :, :7, :10]):
        for b in (bias, None):
            torch.testing.assert_close(
                conv_by_taps(x, weight, b),
                F.conv2d(x, weight, b, padding=kernel // 2),
                rtol=1e-12, atol=1e-12)
    inputs = (padded[:, :, :7, :10].clone().requires_grad_(),
              weight.clone().requires_grad_(), bias.clone().requires_grad_())
    assert torch.autograd.gradcheck(conv_by_taps, inputs)
    for shape in ((2, 6, kernel, kernel + 1), (2, 6, 2, 2)):
        with pytest.raises(ValueError, match='odd square kernel'):
            conv_by_taps(padded, padded.new_zeros(shape), bias)
