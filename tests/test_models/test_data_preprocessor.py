"""ZoomDetDataPreprocessor with real mmdet detectors (tiny, CPU)."""
import copy
import os
import os.path as osp

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from zoom_helpers import (boxes_of, build_detector, first_batch,
                          predictions, zoomdet_cfg)

import zoomdet_mm
from mmdet.registry import MODELS
from tiny_configs import tiny_detector_cfg
from zoomdet_mm.structures import ZoomGrid


class FixedOffsets(nn.Module):
    """Stands in for OffsetNet: a known field, whatever the input."""

    def __init__(self, offsets: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer('offsets', offsets)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.offsets.expand(images.shape[0], -1, -1, -1)


def radial_offsets(strength=0.4, size=(12, 16)) -> torch.Tensor:
    h, w = size
    ys = (torch.arange(h) + 0.5) / h * 2 - 1
    xs = (torch.arange(w) + 0.5) / w * 2 - 1
    py, px = torch.meshgrid(ys, xs, indexing='ij')
    weight = strength * torch.exp(-(px**2 + py**2) / 0.3)
    return torch.stack([-px * weight, -py * weight])[None]


@pytest.mark.parametrize('kind', ['faster_rcnn', 'retinanet'])
def test_zero_offsets_reproduce_the_plain_detector(kind, tiny_coco,
                                                   tmp_path):
    plain_cfg = tiny_detector_cfg(kind, tiny_coco, str(tmp_path))
    plain = build_detector(plain_cfg).eval()
    zoom = build_detector(zoomdet_cfg(kind, tiny_coco, str(tmp_path))).eval()
    missing, unexpected = zoom.load_state_dict(plain.state_dict(),
                                               strict=False)
    assert not unexpected and all(k.startswith('data_preprocessor.')
                                  for k in missing)
    zoomdet_mm.attach(zoom)
    batch = first_batch(plain_cfg, 'test', batch_size=2)
    with torch.no_grad():
        want = predictions(plain.test_step(copy.deepcopy(batch)))
        got = predictions(zoom.test_step(copy.deepcopy(batch)))
    assert sum(len(w[0]) for w in want) > 0
    for (wb, ws, wl), (gb, gs, gl) in zip(want, got):
        torch.testing.assert_close(gb, wb, atol=1e-3, rtol=1e-4)
        torch.testing.assert_close(gs, ws, atol=1e-4, rtol=1e-4)
        assert torch.equal(gl, wl)


def test_predictions_come_back_through_the_grid(tiny_coco, tmp_path):
    """A known non-uniform field: the hooked predictions are the canvas
    predictions mapped by ZoomGrid.to_source and the source scale factor;
    the samples get their source metainfo back."""
    cfg = zoomdet_cfg('faster_rcnn', tiny_coco, str(tmp_path))
    model = build_detector(cfg).eval()
    model.data_preprocessor.zoom_generator.offset_net = FixedOffsets(
        radial_offsets())
    zoomdet_mm.attach(model, keep_grid=True)
    batch = first_batch(cfg, 'test', batch_size=2)
    source_meta = [dict(s.metainfo) for s in batch['data_samples']]
    with torch.no_grad():
        data = model.data_preprocessor(copy.deepcopy(batch), False)
        # predict() bypasses forward hooks: canvas coordinates
        raw = model.predict(data['inputs'],
                            copy.deepcopy(data['data_samples']))
        hooked = model(**data, mode='predict')
    assert sum(len(r.pred_instances) for r in raw) > 0
    for r, h, meta in zip(raw, hooked, source_meta):
        grid = h.zoom_grid
        uniform = ZoomGrid.uniform(grid.src_shapes, grid.out_shapes).grid
        assert not torch.allclose(grid.grid, uniform)
        sx, sy = meta['scale_factor']
        want = grid.to_source([r.pred_instances.bboxes])[0] / torch.tensor(
            [sx, sy, sx, sy])
        torch.testing.assert_close(h.pred_instances.bboxes, want)
        assert tuple(h.img_shape) == tuple(meta['img_shape'])
        assert tuple(h.scale_factor) == tuple(meta['scale_factor'])


def shift_offsets(dx: float, dy: float, src_hw: tuple) -> torch.Tensor:
    """The constant field that shifts a uniform resize by ``(dx, dy)``
    source pixels: offsets are in half the valid source side."""
    h, w = src_hw
    return torch.tensor([2 * dx / w, 2 * dy / h])[None, :, None, None]


@pytest.mark.parametrize('kind', ['faster_rcnn', 'retinanet'])
def test_a_constant_shift_moves_gt_and_predictions_by_its_known_amount(
        kind, tiny_coco, tmp_path):
    """Constant offsets of (+3, -2) source px on a canvas the size of the
    source: ``T(p) = p + (3, -2)``, so the GT (integer boxes) moves by
    ``(-3, +2)`` in both modes and the hooked predictions are the canvas
    ones moved by ``(+3, -2)``, clipped to the image, in original pixels
    (the test resize's scale factor undone). Known answers, not the
    grid's own transforms."""
    cfg = zoomdet_cfg(kind, tiny_coco, str(tmp_path))
    model = build_detector(cfg)
    model.data_preprocessor.zoom_generator.offset_net = FixedOffsets(
        shift_offsets(3.0, -2.0, (96, 128)))
    zoomdet_mm.attach(model)
    shift = torch.tensor([3.0, -2.0, 3.0, -2.0])
    batch = first_batch(cfg, 'train')
    source = [boxes_of(s.gt_instances).clone() for s in batch['data_samples']]
    for mode in ('nearest', 'exact'):
        model.data_preprocessor.box_transform = mode
        with torch.no_grad():
            data = model.train().data_preprocessor(copy.deepcopy(batch),
                                                   True)
        for s, src in zip(data['data_samples'], source):
            want = src - shift
            want[:, 0::2] = want[:, 0::2].clamp(0, 128)
            want[:, 1::2] = want[:, 1::2].clamp(0, 96)
            assert s.zoom_unseen == 0
            torch.testing.assert_close(boxes_of(s.gt_instances), want,
                                       atol=1e-4, rtol=0)
    model.eval()
    test_batch = first_batch(cfg, 'test', batch_size=2)
    with torch.no_grad():
        data = model.data_preprocessor(copy.deepcopy(test_batch), False)
        raw = model.predict(data['inputs'],
                            copy.deepcopy(data['data_samples']))
        hooked = model(**data, mode='predict')
    assert sum(len(r.pred_instances) for r in raw) > 0
    for r, h, s in zip(raw, hooked, test_batch['data_samples']):
        sx, sy = s.metainfo['scale_factor']
        want = r.pred_instances.bboxes + shift
        want[:, 0::2] = want[:, 0::2].clamp(0, 128)
        want[:, 1::2] = want[:, 1::2].clamp(0, 96)
        want = want / torch.tensor([sx, sy, sx, sy])
        torch.testing.assert_close(h.pred_instances.bboxes, want,
                                   atol=1e-3, rtol=1e-5)


@pytest.mark.parametrize('kind', ['faster_rcnn', 'retinanet'])
def test_train_step_zooms_gt_and_trains_the_offset_net(kind, tiny_coco,
                                                       tmp_path):
    cfg = zoomdet_cfg(kind, tiny_coco, str(tmp_path))
    model = build_detector(cfg).train()
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    nn.init.normal_(conv.weight, std=1e-3)  # a non-uniform grid
    zoomdet_mm.attach(model)
    batch = first_batch(cfg, 'train')
    source = [boxes_of(s.gt_instances).clone() for s in batch['data_samples']]
    data = model.data_preprocessor(copy.deepcopy(batch), True)
    assert data['inputs'].requires_grad  # detection loss reaches offsets
    for s, src in zip(data['data_samples'], source):
        want = s.zoom_grid.to_zoomed([src])[0]
        assert torch.equal(boxes_of(s.gt_instances), want)
        assert tuple(s.img_shape) == tuple(s.zoom_source_meta['img_shape'])
    losses = model(**data, mode='loss')
    assert torch.isfinite(losses['loss_zoom']) and losses['loss_zoom'] > 0
    assert 'zoom_ratio' in losses
    loss, _ = model.parse_losses(losses)
    loss.backward()
    net = model.data_preprocessor.zoom_generator.offset_net
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None for g in grads)
    assert sum(g.abs().sum() for g in grads) > 0


def test_zoom_loss_gradient_magnifies_the_boxes(tiny_coco, tmp_path):
    """A small step on the zoom loss alone raises the boxes' zoom ratio."""
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    pre = model.data_preprocessor
    batch = first_batch(cfg, 'train')

    def mean_ratio_and_loss():
        data = pre(copy.deepcopy(batch), True)
        return pre.loss_zoom(data['data_samples'])

    before = mean_ratio_and_loss()
    before['loss_zoom'].backward()
    with torch.no_grad():
        for p in pre.zoom_generator.offset_net.parameters():
            if p.grad is not None:
                p -= 1e-4 * p.grad / (p.grad.norm() + 1e-12)
    after = mean_ratio_and_loss()
    assert after['zoom_ratio'] > before['zoom_ratio']
    assert after['loss_zoom'] < before['loss_zoom']


def test_batch_augments_run_on_the_canvas(tiny_coco, tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      batch_augments=[dict(type='BatchFixedSizePad',
                                           size=(128, 160))])
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    data = model.data_preprocessor(first_batch(cfg, 'train'), True)
    assert data['inputs'].shape[-2:] == (128, 160)
    assert all(tuple(s.batch_input_shape) == (128, 160)
               for s in data['data_samples'])


def test_grid_stays_float32_under_autocast(tiny_coco, tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    with torch.autocast('cpu', dtype=torch.bfloat16):
        data = model.data_preprocessor(first_batch(cfg, 'train'), True)
    assert all(s.zoom_grid.grid.dtype == torch.float32
               for s in data['data_samples'])
    assert torch.isfinite(data['inputs']).all()


# ----------------------------------------------------------------------
# clear errors
# ----------------------------------------------------------------------
@pytest.mark.parametrize('training', [True, False])
def test_missing_hook_raises_and_names_the_fix(training, tiny_coco,
                                               tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg)
    batch = first_batch(cfg, 'train' if training else 'test')
    with pytest.raises(RuntimeError, match='BoxWarpHook'):
        model.data_preprocessor(batch, training)


@pytest.mark.parametrize('kwargs, match', [
    (dict(downsample=0.5), 'downsample'),
    (dict(box_transform='bicubic'), 'box_transform'),
    (dict(zoom_loss=dict(type='ZoomLoss', alpha=0.0)), 'alpha'),
    (dict(offset_net=dict(type='OffsetNet', depth=7)), 'depth'),
])
def test_bad_preprocessor_arguments_fail_at_build(kwargs, match):
    import zoomdet_mm  # noqa: F401
    with pytest.raises(ValueError, match=match):
        MODELS.build(dict(type='ZoomDetDataPreprocessor', **kwargs))


def test_attach_refuses_a_plain_detector(tiny_coco, tmp_path):
    plain = build_detector(tiny_detector_cfg('retinanet', tiny_coco,
                                             str(tmp_path)))
    with pytest.raises(TypeError, match='ZoomDetDataPreprocessor'):
        zoomdet_mm.attach(plain)


def test_without_detection_grad_only_the_zoom_loss_trains_offsets(
        tiny_coco, tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      detection_grad=False)
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    data = model.data_preprocessor(first_batch(cfg, 'train'), True)
    assert not data['inputs'].requires_grad
    losses = model(**data, mode='loss')
    losses['loss_zoom'].backward()
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    assert conv.weight.grad.abs().sum() > 0


# ----------------------------------------------------------------------
# the zoom's own random stream, normalisation after the warp, its input
# ----------------------------------------------------------------------
@pytest.mark.parametrize('kind', ['faster_rcnn', 'retinanet'])
def test_the_zoom_leaves_the_detector_initialisation_alone(kind, tiny_coco,
                                                           tmp_path):
    """Same seed, with and without the zoom: every detector tensor is the
    same at initialisation, and so is the global random state after it."""
    plain = build_detector(tiny_detector_cfg(kind, tiny_coco,
                                             str(tmp_path)))
    state_plain = torch.get_rng_state()
    zoom = build_detector(zoomdet_cfg(kind, tiny_coco, str(tmp_path)))
    assert torch.equal(torch.get_rng_state(), state_plain)
    want = plain.state_dict()
    got = {k: v for k, v in zoom.state_dict().items()
           if not k.startswith('data_preprocessor.')}
    assert got.keys() == want.keys()
    for key, value in want.items():
        assert torch.equal(got[key], value), key
    # the zoom modules are random too, and depend on the seed
    other = build_detector(zoomdet_cfg(kind, tiny_coco, str(tmp_path)),
                           seed=1)
    weight = ('data_preprocessor.zoom_generator.offset_net.backbone.conv1.'
              'weight')
    assert not torch.equal(zoom.state_dict()[weight],
                           other.state_dict()[weight])


def test_normalising_after_the_warp_equals_normalising_before(tiny_coco,
                                                              tmp_path):
    """The canvas and the offset network's input equal the parent's
    normalised source warped by the same grid, padding included."""
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      offset_input='point')
    model = build_detector(cfg).eval()
    pre = model.data_preprocessor
    seen = []

    class Recording(FixedOffsets):
        def forward(self, images):
            seen.append(images)
            return super().forward(images)

    pre.zoom_generator.offset_net = Recording(radial_offsets())
    zoomdet_mm.attach(model)
    batch = first_batch(cfg, 'test', batch_size=2)
    with torch.no_grad():
        data = pre(copy.deepcopy(batch), False)
        parent = super(type(pre), pre).forward(copy.deepcopy(batch), False)
    source = parent['inputs']  # normalised, padded, by DetDataPreprocessor
    samples = data['data_samples']
    shapes = [tuple(s.img_shape) for s in samples]
    src_shapes = [tuple(s.zoom_source_meta['img_shape']) for s in samples]
    grid = ZoomGrid.from_offsets(
        radial_offsets().expand(2, -1, -1, -1), src_shapes, shapes,
        out_pad_shape=tuple(data['inputs'].shape[-2:]))
    want = grid.warp(source, padding_value=pre.pad_value)
    torch.testing.assert_close(data['inputs'], want, atol=1e-4, rtol=1e-5)
    small = [(-(-h // 2), -(-w // 2)) for h, w in shapes]
    uniform = ZoomGrid.uniform(src_shapes, small, tuple(seen[0].shape[-2:]))
    torch.testing.assert_close(
        seen[0], uniform.warp(source, padding_value=pre.pad_value),
        atol=1e-4, rtol=1e-5)


def test_reused_source_memory_leaks_nothing_between_batches(tiny_coco,
                                                           tmp_path):
    """The CPU source memory is reused between calls where autograd does
    not keep it: a batch after a larger one zooms exactly as on a fresh
    preprocessor, whatever the memory held (the bilinear taps at an image's
    edge read its padding with weight 0, and 0 x NaN is NaN), and the first
    batch's outputs are untouched by the second call."""
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    model = build_detector(cfg).eval()
    zoomdet_mm.attach(model)
    pre = model.data_preprocessor
    # a shift past the right and bottom edges: the canvas takes the edge
    # pixels there, the taps beyond them have weight 0
    pre.zoom_generator.offset_net = FixedOffsets(torch.full((1, 2, 12, 16),
                                                            0.3))
    fresh = copy.deepcopy(pre)
    assert fresh._source_workspace is None
    large = first_batch(cfg, 'test', batch_size=2)
    small = copy.deepcopy(large)  # its second image padded in the batch
    small['inputs'][1] = small['inputs'][1][:, :-9, :-13]
    h, w = small['data_samples'][1].img_shape
    small['data_samples'][1].set_metainfo(dict(img_shape=(h - 9, w - 13)))
    with torch.no_grad():
        first = pre(copy.deepcopy(large), False)['inputs']
        kept = first.clone()
        memory = pre._source_workspace.data_ptr()
        pre._source_workspace.fill_(float('nan'))
        second = pre(copy.deepcopy(small), False)['inputs']
        want = fresh(copy.deepcopy(small), False)['inputs']
    assert pre._source_workspace.data_ptr() == memory
    assert torch.equal(first, kept)
    assert torch.equal(second, want) and second.isfinite().all()


def test_training_with_detection_grad_keeps_each_source(tiny_coco,
                                                        tmp_path):
    """With the detection loss reaching the grid through the warp, the
    source stays alive in the graph until the backward: two forwards
    before two backwards must not share its memory."""
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      detection_grad=True)
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    losses = []
    for _ in range(2):
        data = model.data_preprocessor(first_batch(cfg, 'train'), True)
        assert data['inputs'].requires_grad
        losses.append(sum(v for k, v in model(**data, mode='loss').items()
                          if 'loss' in k and isinstance(v, torch.Tensor)))
    for loss in losses:
        loss.backward()
    assert model.data_preprocessor._source_workspace is None


def test_area_offset_input_sees_what_point_sampling_skips(
        tiny_coco, tmp_path):
    """A 2 x 2 px bright object between the sampling points of a 6x
    reduction: point sampling misses it, the area input shows it with its
    mean over the footprint, and keeps a flat image flat."""
    import zoomdet_mm.models  # noqa: F401
    pre = {mode: MODELS.build(dict(
        type='ZoomDetDataPreprocessor', downsample=6.0, offset_input=mode,
        mean=[0.0] * 3, std=[1.0] * 3)) for mode in ('point', 'area')}
    source = torch.zeros(1, 3, 96, 96)
    source[..., 6:8, 6:8] = 255.0  # centres of 6x pixels at 3, 9, 15 ...
    small = {mode: p.make_offset_input(source, [(96, 96)], [(96, 96)],
                                       (96, 96))
             for mode, p in pre.items()}
    assert small['point'].shape == small['area'].shape == (1, 3, 16, 16)
    assert small['point'].max() == 0
    want = torch.zeros(1, 3, 16, 16)
    want[..., 1, 1] = 255.0 * 4 / 36
    torch.testing.assert_close(small['area'], want)
    flat = torch.full((1, 3, 96, 96), 100.0)
    torch.testing.assert_close(pre['area'].make_offset_input(
        flat, [(96, 96)], [(96, 96)], (96, 96)), torch.full(
            (1, 3, 16, 16), 100.0))


@pytest.mark.parametrize('source,size', [((96, 72), (16, 12)),
                                         ((96, 72), (16, 24)),
                                         ((97, 70), (16, 12))])
def test_area_downsample_is_the_footprint_mean(source, size):
    """The area input: each pixel the mean of the source pixels of its
    footprint (brute force where the reduction is an integer, the adaptive
    pooling's windows where it is not)."""
    from zoomdet_mm.models.data_preprocessors.offset_input import \
        area_downsample as _area_downsample
    gen = torch.Generator().manual_seed(0)
    image = torch.rand(1, 3, *source, generator=gen, dtype=torch.float64)
    out = _area_downsample(image, size)
    assert out.shape == (1, 3) + size
    torch.testing.assert_close(out, F.adaptive_avg_pool2d(image, size))
    (hs, ws), (h, w) = source, size
    if hs % h == 0 and ws % w == 0:
        ky, kx = hs // h, ws // w
        want = image.reshape(1, 3, h, ky, w, kx).mean(dim=(3, 5))
        torch.testing.assert_close(out, want)
        # of a cast uint8 image, avg_pool2d's values exactly (the
        # benchmark's runs were made with it)
        pixels = (image * 255).round().float()
        assert torch.equal(_area_downsample(pixels, size),
                           F.avg_pool2d(pixels, (ky, kx)))
    # a uint8 image (PackZoomDetInputs, in the data workers): bitwise the
    # means of its float cast, on either path
    pixels = (image * 255).round().to(torch.uint8)
    got = _area_downsample(pixels, size)
    assert got.dtype == torch.float32
    assert torch.equal(got, _area_downsample(pixels.float(), size))


@pytest.mark.parametrize('source,size', [((96, 72), (16, 12)),
                                         ((96, 72), (16, 24)),
                                         ((97, 70), (16, 12))])
@pytest.mark.parametrize('padded', [False, True])
def test_footprint_range_is_max_minus_min(source, size, padded):
    """The range channel of ``'area_range'``: per channel, max - min over
    the area input's footprints (brute force where the reduction is an
    integer, the adaptive pooling's windows where it is not), also on the
    valid part of a padded batch (a strided view)."""
    from zoomdet_mm.models.data_preprocessors.offset_input import \
        footprint_range as _footprint_range
    gen = torch.Generator().manual_seed(0)
    batch = torch.rand(1, 3, source[0] + 5 * padded, source[1] + 7 * padded,
                       generator=gen, dtype=torch.float64)
    image = batch[..., :source[0], :source[1]]
    out = _footprint_range(image, size)
    assert out.shape == (1, 3) + size
    torch.testing.assert_close(out, F.adaptive_max_pool2d(image, size)
                               + F.adaptive_max_pool2d(-image, size))
    (hs, ws), (h, w) = source, size
    if hs % h == 0 and ws % w == 0:
        blocks = image.reshape(1, 3, h, hs // h, w, ws // w)
        want = blocks.amax(dim=(3, 5)) - blocks.amin(dim=(3, 5))
        torch.testing.assert_close(out, want)
    # uint8 (the packed source): the float image's range, in float
    pixels = (batch * 255).round().to(torch.uint8)[..., :hs, :ws]
    spread = _footprint_range(pixels, size)
    assert spread.dtype == torch.float32
    assert torch.equal(spread, _footprint_range(pixels.float(), size))


def test_area_range_input_keeps_a_small_objects_contrast():
    """``'area_range'``: the normalised footprint mean (the channel order
    converted), then each footprint's range over std, 0 in the padding: a
    2 x 2 px object in a 6 x 6 footprint reads 4/36 of its contrast in the
    mean and all of it in the range; a flat image has zero range."""
    import zoomdet_mm.models  # noqa: F401
    mean, std = [10.0, 20.0, 30.0], [2.0, 4.0, 5.0]
    pre = {mode: MODELS.build(dict(
        type='ZoomDetDataPreprocessor', downsample=6.0, offset_input=mode,
        mean=mean, std=std, bgr_to_rgb=True,
        offset_net=dict(type='OffsetNet', base_channels=8,
                        in_channels=6 if mode == 'area_range' else 3)))
        for mode in ('area', 'area_range')}
    source = torch.zeros(1, 3, 96, 96)
    source[:, 0, 6:8, 6:8] = 180.0  # only the first (B) channel
    small = {mode: p.make_offset_input(source, [(90, 84)], [(90, 84)],
                                       (96, 96))
             for mode, p in pre.items()}
    assert small['area_range'].shape == (1, 6, 16, 16)
    torch.testing.assert_close(small['area_range'][:, :3], small['area'])
    want = torch.zeros(1, 3, 16, 16)
    want[:, 2, 1, 1] = 180.0 / std[2]  # B -> the third channel in RGB
    torch.testing.assert_close(small['area_range'][:, 3:], want)
    assert small['area'][0, 2, 1, 1] == pytest.approx(
        (180.0 * 4 / 36 - mean[2]) / std[2])
    flat = torch.full((1, 3, 96, 96), 100.0)
    spread = pre['area_range'].make_offset_input(
        flat, [(96, 96)], [(96, 96)], (96, 96))[:, 3:]
    assert spread.abs().max() == 0


def test_area_range_input_from_the_packed_uint8_source(tiny_coco, tmp_path):
    """Through the preprocessor, the range read off the packed uint8
    images (a padded batch of two sizes) gives exactly the offset input
    of the cast float batch."""
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      offset_input='area_range',
                      offset_net=dict(type='OffsetNet', base_channels=8,
                                      in_channels=6))
    pre = build_detector(cfg).data_preprocessor
    batch = first_batch(cfg, 'test', batch_size=2)
    batch['inputs'][1] = batch['inputs'][1][:, :-12, :-18]
    h, w = batch['data_samples'][1].img_shape
    batch['data_samples'][1].set_metainfo(dict(img_shape=(h - 12,
                                                          w - 18)))
    data, packed = pre._source_batch(copy.deepcopy(batch), False)
    assert [p.dtype for p in packed] == [torch.uint8] * 2
    src = [tuple(s.img_shape) for s in data['data_samples']]
    canvas = [tuple(s.metainfo.get('zoom_canvas_shape', s.img_shape))
              for s in data['data_samples']]
    pad = pre.padded((max(c[0] for c in canvas), max(c[1] for c in canvas)))
    got = pre.make_offset_input(data['inputs'], src, canvas, pad, packed)
    want = pre.make_offset_input(data['inputs'], src, canvas, pad)
    assert got.shape[1] == 6 and got[:, 3:].abs().max() > 0
    assert torch.equal(got, want)


def _zoom_batch(pack: str, mode: str = 'area_range',
                downsample: float = 2.0, flips=(False, True),
                train: bool = False, tta: bool = False) -> dict:
    """Two frames of two sizes (a padded batch) through ZoomResize (canvas
    64 x 48, source up to 256 x 192: 8 x 8 footprints in the first,
    non-integer ones in the second), a flip each and ``pack``; with
    ``tta``, mmdet's TestTimeAug of each frame flipped and not."""
    import numpy as np
    from mmcv.transforms import TestTimeAug  # noqa: F401  (registers it)
    from mmengine.dataset import Compose, pseudo_collate
    from mmdet.structures.bbox import HorizontalBoxes
    meta_keys = ('img_id', 'img_path', 'ori_shape', 'img_shape',
                 'scale_factor', 'flip', 'flip_direction',
                 'zoom_canvas_shape')
    packing = dict(type=pack, meta_keys=meta_keys)
    if pack == 'PackZoomDetInputs':
        packing.update(offset_input=mode, downsample=downsample)
    resize = dict(type='ZoomResize', scale=(64, 48),
                  max_source_scale=(256, 192))
    rng = np.random.default_rng(5)
    items = []
    for index, ((h, w), flip) in enumerate(zip([(192, 256), (150, 170)],
                                               flips)):
        frame = dict(
            img=rng.integers(0, 256, (h, w, 3), np.uint8), img_id=index,
            img_path=f'{index}.jpg', img_shape=(h, w), ori_shape=(h, w),
            gt_bboxes=HorizontalBoxes(np.array(
                [[10., 20., 30., 32.], [100., 50., 140., 90.]], np.float32)),
            gt_bboxes_labels=np.array([0, 2]),
            gt_ignore_flags=np.array([False, False]))
        if tta:
            steps = [resize, dict(type='TestTimeAug', transforms=[
                [dict(type='RandomFlip', prob=1.0),
                 dict(type='RandomFlip', prob=0.0)], [packing]])]
        else:
            steps = [resize, dict(type='RandomFlip', prob=float(flip)),
                     packing]
        items.append(Compose(steps)(frame))
    return pseudo_collate(items)


def _zoom_detector(tiny_coco, tmp_path, mode: str = 'area_range'):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      offset_input=mode, downsample=2.0,
                      offset_net=dict(type='OffsetNet', base_channels=8,
                                      in_channels=6 if mode == 'area_range'
                                      else 3))
    model = build_detector(cfg)
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    with torch.no_grad():  # a zoom that depends on the input
        conv.weight.normal_(0.0, 0.05,
                            generator=torch.Generator().manual_seed(0))
    zoomdet_mm.attach(model)
    return model


def _record_offset_inputs(pre, monkeypatch) -> list:
    """The generator inputs ``pre`` makes, recorded as it runs."""
    made = []
    original = pre.make_offset_input

    def record(*args, **kwargs):
        made.append(original(*args, **kwargs).clone())
        return made[-1]

    monkeypatch.setattr(pre, 'make_offset_input', record)
    return made


def _forbid_main_process_filters(monkeypatch) -> None:
    """Fail if the preprocessor filters the source itself."""
    from zoomdet_mm.models.data_preprocessors import offset_input

    def forbidden(*args, **kwargs):
        raise AssertionError('the main process filtered the source')

    monkeypatch.setattr(offset_input, 'area_downsample', forbidden)
    monkeypatch.setattr(offset_input, 'footprint_range', forbidden)


@pytest.mark.parametrize('mode', ['area', 'area_range'])
@pytest.mark.parametrize('training', [False, True])
def test_packed_offset_input_gives_the_same_zoom(mode, training, tiny_coco,
                                                 tmp_path, monkeypatch):
    """PackZoomDetInputs (the input computed in the data workers) on a
    padded batch of two sizes, one flipped: the preprocessor uses it and
    filters nothing itself, and the generator input, the canvas and the
    moved GT are bitwise those of PackDetInputs (the input computed in the
    main process); the field is not left on the samples."""
    model = _zoom_detector(tiny_coco, tmp_path, mode).train(training)
    pre = model.data_preprocessor
    made = _record_offset_inputs(pre, monkeypatch)
    with torch.no_grad():
        want = pre(_zoom_batch('PackDetInputs', mode), training)
        _forbid_main_process_filters(monkeypatch)
        got = pre(_zoom_batch('PackZoomDetInputs', mode), training)
    # canvases 48 x 64 and 48 x 54, padded to 64 x 64 (pad_size_divisor)
    assert want['inputs'].shape[-2:] == (64, 64)
    assert made[0].shape == (2, 6 if mode == 'area_range' else 3, 32, 32)
    assert torch.equal(made[1], made[0])
    assert torch.equal(got['inputs'], want['inputs'])
    for g, w in zip(got['data_samples'], want['data_samples']):
        assert 'zoom_offset_input' not in g
        assert g.img_shape == w.img_shape
        if training:
            assert torch.equal(boxes_of(g.gt_instances),
                               boxes_of(w.gt_instances))


def test_packed_offset_input_may_be_missing_for_some_images(
        tiny_coco, tmp_path, monkeypatch):
    """A batch where one sample carries the worker's input and the other
    does not (e.g. datasets with different pipelines): the second is
    computed in the main process, the batch is the same."""
    model = _zoom_detector(tiny_coco, tmp_path).eval()
    pre = model.data_preprocessor
    made = _record_offset_inputs(pre, monkeypatch)
    mixed = _zoom_batch('PackZoomDetInputs')
    del mixed['data_samples'][1].zoom_offset_input
    with torch.no_grad():
        want = pre(_zoom_batch('PackDetInputs'), False)
        got = pre(mixed, False)
    assert torch.equal(made[1], made[0])
    assert torch.equal(got['inputs'], want['inputs'])


def test_packed_offset_input_under_flip_tta(tiny_coco, tmp_path,
                                            monkeypatch):
    """tools/test.py --tta (DetTTAModel, each frame flipped and not, the
    config's tta_pipeline ending in PackZoomDetInputs): every view uses
    its own packed input, and the merged predictions are those of the
    PackDetInputs pipeline."""
    from mmdet.models.test_time_augs import DetTTAModel
    from mmengine.config import ConfigDict
    model = _zoom_detector(tiny_coco, tmp_path).eval()
    model.bbox_head.test_cfg.score_thr = 0.0  # random weights score low
    tta = DetTTAModel(module=model, tta_cfg=ConfigDict(
        nms=dict(type='nms', iou_threshold=0.5), max_per_img=100))
    zoomdet_mm.attach(tta)
    made = _record_offset_inputs(model.data_preprocessor, monkeypatch)
    with torch.no_grad():
        want = tta.test_step(_zoom_batch('PackDetInputs', tta=True))
        _forbid_main_process_filters(monkeypatch)
        got = tta.test_step(_zoom_batch('PackZoomDetInputs', tta=True))
    assert len(made) == 4  # two views, each run twice
    assert torch.equal(made[2], made[0]) and torch.equal(made[3], made[1])
    assert not torch.equal(made[0], made[1])  # flipped, then not
    assert sum(len(w[0]) for w in predictions(want)) > 0
    for (wb, ws, wl), (gb, gs, gl) in zip(predictions(want),
                                          predictions(got)):
        assert torch.equal(gb, wb) and torch.equal(gs, ws)
        assert torch.equal(gl, wl)


@pytest.mark.parametrize('change,match', [
    (dict(downsample=4.0), r'downsample=4\.0\).*downsample=2\.0'),
    (dict(mode='area'), r"offset_input='area'.*offset_input='area_range'"),
])
def test_packed_offset_input_of_other_settings_fails(change, match,
                                                     tiny_coco, tmp_path):
    """An input packed for another downsample or offset_input names both
    settings and the fix."""
    model = _zoom_detector(tiny_coco, tmp_path)  # the hook's detector
    pre = model.data_preprocessor
    with pytest.raises(ValueError, match=match) as error:
        pre(_zoom_batch('PackZoomDetInputs', **change), False)
    assert 'PackZoomDetInputs of every pipeline' in str(error.value)


def test_packed_offset_input_of_another_canvas_fails(tiny_coco, tmp_path):
    """An input packed for another canvas (the canvas changed after the
    packing) fails, naming the shapes and the packing rule."""
    model = _zoom_detector(tiny_coco, tmp_path)  # the hook's detector
    pre = model.data_preprocessor
    batch = _zoom_batch('PackZoomDetInputs')
    batch['data_samples'][1].set_metainfo(dict(zoom_canvas_shape=(40, 64)))
    with pytest.raises(ValueError, match=r"sample 1's zoom_offset_input "
                       r'has shapes \[\(3, 24, 27\), \(3, 24, 27\)\].*'
                       r'needs \(3, 20, 32\).*zoom_canvas_shape'):
        pre(batch, False)


def test_packed_offset_input_for_point_sampling_fails(tiny_coco, tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      offset_input='point', downsample=2.0)
    model = build_detector(cfg)
    zoomdet_mm.attach(model)
    with pytest.raises(ValueError, match="offset_input='point'"):
        model.data_preprocessor(_zoom_batch('PackZoomDetInputs'), False)


def test_area_range_needs_a_six_channel_network():
    import zoomdet_mm.models  # noqa: F401
    with pytest.raises(ValueError, match='in_channels=6'):
        MODELS.build(dict(type='ZoomDetDataPreprocessor',
                          offset_input='area_range',
                          offset_net=dict(type='OffsetNet', base_channels=8)))


def test_bad_offset_input_fails_at_build():
    import zoomdet_mm  # noqa: F401
    with pytest.raises(ValueError, match='offset_input'):
        MODELS.build(dict(type='ZoomDetDataPreprocessor',
                          offset_input='antialias'))


def test_offset_jitter_warps_in_training_only(tiny_coco, tmp_path):
    """Random offsets on top of the learned ones: training canvases and GT
    move with them, prediction is the plain (zero-offset) zoom."""
    jitter = dict(type='RandomOffsets', std=0.05, seed=3)
    plain_cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      offset_jitter=jitter)
    plain, model = build_detector(plain_cfg), build_detector(cfg)
    for m in (plain, model):
        zoomdet_mm.attach(m)
    batch = first_batch(cfg, 'train')
    train = [m.train().data_preprocessor(copy.deepcopy(batch), True)
             for m in (plain, model)]
    assert not torch.allclose(train[0]['inputs'], train[1]['inputs'])
    source = [boxes_of(s.gt_instances) for s in batch['data_samples']]
    for s, src in zip(train[1]['data_samples'], source):
        # the GT moved by the jittered grid the canvas was sampled with
        assert torch.equal(boxes_of(s.gt_instances),
                           s.zoom_grid.to_zoomed([src])[0])
    jittered = train[1]['data_samples'][0].zoom_grid
    assert not torch.allclose(jittered.grid,
                              train[0]['data_samples'][0].zoom_grid.grid)
    test_batch = first_batch(cfg, 'test', batch_size=2)
    with torch.no_grad():
        test = [m.eval().data_preprocessor(copy.deepcopy(test_batch), False)
                for m in (plain, model)]
    assert torch.equal(test[0]['inputs'], test[1]['inputs'])


def test_separable_field_trains_and_starts_uniform(tiny_coco, tmp_path):
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      field='separable', box_transform='exact')
    model = build_detector(cfg).train()
    zoomdet_mm.attach(model)
    batch = first_batch(cfg, 'train')
    data = model.data_preprocessor(copy.deepcopy(batch), True)
    for s in data['data_samples']:  # a zero output: the uniform grid
        uniform = ZoomGrid.uniform(s.zoom_grid.src_shapes,
                                   s.zoom_grid.out_shapes)
        torch.testing.assert_close(s.zoom_grid.grid, uniform.grid)
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    nn.init.normal_(conv.weight, std=0.5)
    data = model.data_preprocessor(copy.deepcopy(batch), True)
    grid = data['data_samples'][0].zoom_grid
    g = grid.points(0)
    # rows and columns zoomed, nothing folded
    assert torch.equal(g[..., 0], g[:1, :, 0].expand_as(g[..., 0]))
    assert (g[:, 1:, 0] > g[:, :-1, 0]).all()
    assert not torch.allclose(g, ZoomGrid.uniform(
        grid.src_shapes, grid.out_shapes).points(0))
    losses = model(**data, mode='loss')
    loss, _ = model.parse_losses(losses)
    loss.backward()
    assert torch.isfinite(loss) and conv.weight.grad.abs().sum() > 0


@pytest.mark.parametrize('kwargs, match', [
    (dict(field='radial'), 'field'),
    (dict(field='separable', max_axis_zoom=1.0), 'max_axis_zoom'),
    (dict(field='separable', offset_jitter=dict(type='RandomOffsets')),
     'offset_jitter'),
])
def test_bad_field_arguments_fail_at_build(kwargs, match):
    import zoomdet_mm  # noqa: F401
    with pytest.raises(ValueError, match=match):
        MODELS.build(dict(type='ZoomDetDataPreprocessor', **kwargs))


def test_det_inferencer_without_annotations(tiny_coco, tmp_path):
    """A test pipeline without LoadAnnotations (an inference-only config)
    still packs an empty ``gt_instances``: the hook must map the
    predictions back without GT zoom ratios. At zero offsets mmdet's
    DetInferencer gives the plain model's result, in image pixels."""
    from mmdet.apis import DetInferencer
    plain_cfg = tiny_detector_cfg('retinanet', tiny_coco, str(tmp_path))
    plain = build_detector(plain_cfg).eval()
    zoom_cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    zoom = build_detector(zoom_cfg).eval()
    zoom.load_state_dict(plain.state_dict(), strict=False)
    image = osp.join(tiny_coco['data_root'], tiny_coco['img_prefix'],
                     sorted(os.listdir(osp.join(tiny_coco['data_root'],
                                                tiny_coco['img_prefix'])))[0])
    got_want = []
    for cfg, model in ((plain_cfg, plain), (zoom_cfg, zoom)):
        pipeline = cfg.test_dataloader.dataset.pipeline
        cfg.test_dataloader.dataset.pipeline = [
            t for t in pipeline if t['type'] != 'LoadAnnotations']
        ckpt = str(tmp_path / f'{id(model)}.pth')
        torch.save(dict(state_dict=model.state_dict(),
                        meta=dict(dataset_meta=dict(
                            classes=tuple(tiny_coco['classes'])))), ckpt)
        inferencer = DetInferencer(model=cfg, weights=ckpt, device='cpu',
                                   show_progress=False)
        if model is zoom:
            zoomdet_mm.attach(inferencer.model)
        out = inferencer(image, return_datasamples=True)['predictions'][0]
        assert 'zoom_grid' not in out
        got_want.append(out.pred_instances)
    want, got = got_want
    assert len(want) > 0
    torch.testing.assert_close(got.bboxes, want.bboxes, atol=1e-3, rtol=1e-4)
    torch.testing.assert_close(got.scores, want.scores, atol=1e-4, rtol=1e-4)
    assert torch.equal(got.labels, want.labels)
