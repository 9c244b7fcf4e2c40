"""What moves to the canvas in training besides boxes (instance masks,
semantic maps), what the canvas cannot show (ignored boxes), and the mask
and panoptic detectors through the override."""
import copy

import numpy as np
import pytest
import torch
import torch.nn as nn
from mmengine.config import Config
from mmengine.structures import InstanceData, PixelData

import zoomdet_mm
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.mask import BitmapMasks, PolygonMasks
from mmdet.testing import demo_mm_inputs
from mmdet.utils import register_all_modules
from tiny_configs import MMDET_CONFIGS, NECK_CHANNELS, _shrink_two_stage

register_all_modules()


#: Holders stay alive for the test session: the preprocessor keeps only a
#: weak reference to the detector its hook is on.
_HOLDERS = []


class Holder(nn.Module):

    def __init__(self, preprocessor: nn.Module) -> None:
        super().__init__()
        self.data_preprocessor = preprocessor
        _HOLDERS.append(self)


class ConstantOffsets(nn.Module):
    """A constant offset field ``(du, dv)``, whatever the input."""

    def __init__(self, du: float, dv: float = 0.0) -> None:
        super().__init__()
        self.register_buffer('value', torch.tensor([du, dv]))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, _, h, w = images.shape
        return self.value[None, :, None, None].expand(b, 2, h, w)


class RadialOffsets(nn.Module):
    """A smooth non-uniform field: magnifies the image centre."""

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, _, h, w = images.shape
        ys = (torch.arange(h) + 0.5) / h * 2 - 1
        xs = (torch.arange(w) + 0.5) / w * 2 - 1
        py, px = torch.meshgrid(ys, xs, indexing='ij')
        weight = 0.4 * torch.exp(-(px**2 + py**2) / 0.3)
        return torch.stack([-px * weight, -py * weight])[None].expand(
            b, -1, -1, -1)


def zoom_with(offsets: nn.Module, **kwargs) -> nn.Module:
    pre = MODELS.build(dict(type='ZoomDetDataPreprocessor', **kwargs))
    pre.zoom_generator.offset_net = offsets
    zoomdet_mm.attach(Holder(pre))
    return pre


def sample(h: int, w: int, boxes, labels=None, ignored=None) -> DetDataSample:
    s = DetDataSample(metainfo=dict(img_shape=(h, w), ori_shape=(h, w),
                                    scale_factor=(1.0, 1.0)))
    b = torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4)
    s.gt_instances = InstanceData(
        bboxes=b, labels=torch.as_tensor(
            labels if labels is not None else [0] * len(b)))
    if ignored is not None:
        s.ignored_instances = InstanceData(
            bboxes=torch.tensor(ignored, dtype=torch.float32).reshape(-1, 4),
            labels=torch.zeros(len(ignored), dtype=torch.long))
    return s


# ----------------------------------------------------------------------
# boxes the canvas cannot show
# ----------------------------------------------------------------------
def test_boxes_in_a_strip_the_canvas_never_samples_become_ignored():
    """du = 0.5 shifts every sample right by a quarter of the width: the
    left 16 px of a 64 px source are never sampled. A box inside that strip
    moves to ignored_instances (and is counted), a box straddling its edge
    and a box elsewhere stay GT."""
    pre = zoom_with(ConstantOffsets(0.5), box_transform='exact')
    gt = [[2., 4., 10., 12.], [12., 20., 24., 30.], [30., 30., 40., 40.]]
    s = sample(48, 64, gt, labels=[3, 4, 5], ignored=[[0., 0., 5., 5.]])
    data = {'inputs': [torch.randint(0, 256, (3, 48, 64), dtype=torch.uint8)],
            'data_samples': [s]}
    out = pre(data, training=True)['data_samples'][0]
    assert out.zoom_unseen == 1
    assert out.gt_instances.labels.tolist() == [4, 5]
    assert len(out.ignored_instances) == 2
    assert out.ignored_instances.labels.tolist() == [0, 3]
    # the kept GT moves by the known shift, -16 px in x, and is clipped
    # to the canvas: T(p) = p + (16, 0), not the grid's own to_zoomed
    want = torch.tensor([[0., 20., 8., 30.], [14., 30., 24., 40.]])
    torch.testing.assert_close(out.gt_instances.bboxes, want, atol=1e-4,
                               rtol=0)
    logged = pre.loss_zoom([out])
    assert logged['zoom_unseen_boxes'].item() == 1.0
    assert len(out.zoom_ratios.ratios) == 3  # the loss still sees all


def test_at_zero_offsets_no_box_is_unseen():
    pre = zoom_with(ConstantOffsets(0.0))
    s = sample(48, 64, [[0., 0., 1., 1.], [63., 47., 64., 48.]])
    data = {'inputs': [torch.zeros(3, 48, 64)], 'data_samples': [s]}
    out = pre(data, training=True)['data_samples'][0]
    assert out.zoom_unseen == 0 and len(out.gt_instances) == 2
    assert 'ignored_instances' not in out or not len(out.ignored_instances)


# ----------------------------------------------------------------------
# masks and semantic maps
# ----------------------------------------------------------------------
def nearest_reference(grid, maps: np.ndarray, fill, extent):
    """Brute force: each valid canvas pixel takes the source pixel its
    mapped centre falls in."""
    g = grid.grid[0].numpy()
    h, w = grid.out_shapes[0]
    hs, ws = grid.src_shapes[0]
    u = np.clip(np.floor(g[:h, :w, 0]), 0, ws - 1).astype(int)
    v = np.clip(np.floor(g[:h, :w, 1]), 0, hs - 1).astype(int)
    out = np.full((maps.shape[0], ) + extent, fill, dtype=maps.dtype)
    out[:, :h, :w] = maps[:, v, u]
    return out


@pytest.mark.parametrize('pad_mask', [False, True])
def test_bitmap_masks_and_semantic_maps_follow_the_grid(pad_mask):
    """A mixed-size batch under a non-uniform field: every mask and map
    equals the brute-force nearest resampling, padded like the parent."""
    pre = zoom_with(RadialOffsets(), pad_mask=pad_mask, pad_seg=pad_mask,
                    seg_pad_value=255)
    shapes = [(40, 56), (32, 48)]
    rng = np.random.default_rng(0)
    samples, masks, segs = [], [], []
    for h, w in shapes:
        s = sample(h, w, [[4., 4., 20., 20.], [10., 8., 30., 28.]])
        m = (rng.random((2, h, w)) > 0.5).astype(np.uint8)
        seg = torch.from_numpy(rng.integers(0, 9, (1, h, w))).to(torch.uint8)
        s.gt_instances.masks = BitmapMasks(m, h, w)
        s.gt_sem_seg = PixelData(sem_seg=seg)
        samples.append(s)
        masks.append(m)
        segs.append(seg.numpy())
    data = {'inputs': [torch.zeros(3, h, w) for h, w in shapes],
            'data_samples': samples}
    out = pre(data, training=True)['data_samples']
    pad = tuple(out[0].batch_input_shape)
    for s, m, seg, shape in zip(out, masks, segs, shapes):
        extent = pad if pad_mask else shape
        grid = s.zoom_grid
        got = s.gt_instances.masks
        assert (got.height, got.width) == extent
        assert np.array_equal(got.masks,
                              nearest_reference(grid, m, 0, extent))
        assert np.array_equal(s.gt_sem_seg.sem_seg.numpy(),
                              nearest_reference(grid, seg, 255, extent))
    assert not np.array_equal(out[0].gt_instances.masks.masks, masks[0])


def test_polygon_masks_move_by_the_point_transform():
    pre = zoom_with(RadialOffsets(), box_transform='exact')
    polygon = np.array([5., 5., 30., 6., 28., 25., 7., 20.])
    s = sample(40, 56, [[5., 5., 30., 25.]])
    s.gt_instances.masks = PolygonMasks([[polygon]], 40, 56)
    data = {'inputs': [torch.zeros(3, 40, 56)], 'data_samples': [s]}
    out = pre(data, training=True)['data_samples'][0]
    got = out.gt_instances.masks
    assert isinstance(got, PolygonMasks)
    want = out.zoom_grid.points_to_zoomed(
        0, torch.from_numpy(polygon).float().reshape(-1, 2), mode='exact')
    np.testing.assert_allclose(got.masks[0][0], want.reshape(-1).numpy(),
                               atol=1e-5)
    assert not np.allclose(got.masks[0][0], polygon, atol=0.5)


# ----------------------------------------------------------------------
# Mask R-CNN and Panoptic FPN through the override
# ----------------------------------------------------------------------
def tiny_mask_model(base: str) -> Config:
    model = Config.fromfile(f'{MMDET_CONFIGS}/{base}').model
    _shrink_two_stage(model, 3)
    model.roi_head.mask_roi_extractor.out_channels = NECK_CHANNELS
    model.roi_head.mask_head.update(in_channels=NECK_CHANNELS,
                                    conv_out_channels=16, num_classes=3)
    if 'semantic_head' in model:  # Panoptic FPN
        model.semantic_head.update(in_channels=NECK_CHANNELS,
                                   inner_channels=16, num_things_classes=3,
                                   num_stuff_classes=2,
                                   norm_cfg=dict(type='GN', num_groups=4,
                                                 requires_grad=True))
        model.panoptic_fusion_head.update(num_things_classes=3,
                                          num_stuff_classes=2)
    return model


def build_pair(base: str):
    model = tiny_mask_model(base)
    torch.manual_seed(0)
    plain = MODELS.build(copy.deepcopy(model))
    plain.init_weights()
    model.data_preprocessor.update(type='ZoomDetDataPreprocessor',
                                   box_transform='exact')
    zoom = MODELS.build(model)
    zoom.load_state_dict(plain.state_dict(), strict=False)
    zoomdet_mm.attach(zoom)
    return plain, zoom


def mask_batch(with_semantic: bool):
    data = demo_mm_inputs(2, [[3, 64, 80], [3, 56, 72]], num_classes=3,
                          with_mask=True, with_semantic=with_semantic,
                          use_box_type=True)
    for s in data['data_samples']:
        s.set_metainfo(dict(scale_factor=(1.0, 1.0)))
        del s.ignored_instances
        if with_semantic:
            s.gt_sem_seg.sem_seg = s.gt_sem_seg.sem_seg.clamp(max=4)
    return data


@pytest.mark.parametrize('base', [
    'mask_rcnn/mask-rcnn_r50_fpn_1x_coco.py',
    'panoptic_fpn/panoptic-fpn_r50_fpn_1x_coco.py'])
def test_mask_detectors_at_zero_offsets_are_the_plain_ones(base):
    """Losses (masks and semantic maps moved to the canvas) and predicted
    masks / panoptic maps (mapped back) equal the plain detector's."""
    plain, zoom = build_pair(base)
    panoptic = 'panoptic' in base
    data = mask_batch(with_semantic=panoptic)
    torch.manual_seed(1)
    want = plain(**plain.data_preprocessor(copy.deepcopy(data), True),
                 mode='loss')
    torch.manual_seed(1)
    got = zoom(**zoom.data_preprocessor(copy.deepcopy(data), True),
               mode='loss')
    for key, value in want.items():
        torch.testing.assert_close(sum(got[key]) if isinstance(
            got[key], list) else got[key], sum(value) if isinstance(
                value, list) else value, atol=2e-4, rtol=1e-4, msg=key)
    plain.eval()
    zoom.eval()
    with torch.no_grad():
        want = plain.test_step(copy.deepcopy(data))
        got = zoom.test_step(copy.deepcopy(data))
    for g, w in zip(got, want):
        if panoptic:
            assert torch.equal(g.pred_panoptic_seg.sem_seg,
                               w.pred_panoptic_seg.sem_seg)
        else:
            assert g.pred_instances.masks.shape == w.pred_instances.masks.shape
            assert len(w.pred_instances) > 0
            mismatch = (g.pred_instances.masks
                        != w.pred_instances.masks).float().mean()
            assert mismatch < 1e-3
        assert tuple(g.ori_shape) == tuple(w.ori_shape)


# ----------------------------------------------------------------------
# predictions back to the original image, and what stays on a sample
# ----------------------------------------------------------------------
def predicted_sample(keep_scale: float = 0.5) -> tuple:
    """A canvas prediction under a non-uniform field: the source mask of a
    disc, warped to the canvas (what a perfect mask head would predict
    there), for an original image twice the source."""
    from zoomdet_mm.structures import ZoomGrid
    src = (40, 56)
    small = torch.zeros(1, 3, 12, 16)
    grid = ZoomGrid.from_offsets(RadialOffsets()(small), src, src)
    ys, xs = torch.meshgrid(torch.arange(80.) + 0.5, torch.arange(112.) + 0.5,
                            indexing='ij')
    original = ((xs - 60)**2 + (ys - 38)**2) < 22**2
    source = torch.nn.functional.interpolate(
        original[None, None].float(), size=src, mode='bilinear',
        align_corners=False)[0] >= 0.5
    canvas = grid.warp(source[None].float(), mode='nearest')[0] >= 0.5
    s = DetDataSample(metainfo=dict(
        zoom_grid=grid, img_shape=src, ori_shape=src, scale_factor=(1., 1.),
        zoom_source_meta=dict(img_shape=src, ori_shape=(80, 112),
                              scale_factor=(keep_scale, keep_scale))))
    s.pred_instances = InstanceData(
        bboxes=torch.tensor([[10., 5., 40., 35.]]), scores=torch.ones(1),
        labels=torch.zeros(1, dtype=torch.long), masks=canvas)
    s.gt_instances = InstanceData(bboxes=torch.tensor([[40., 20., 80., 56.],
                                                       [0., 0., 8., 8.]]))
    return s, original, canvas


def test_predicted_masks_come_back_to_the_original_image():
    from zoomdet_mm.models import ZoomDetDataPreprocessor
    s, original, canvas = predicted_sample()
    ZoomDetDataPreprocessor.restore_predictions([s])
    masks = s.pred_instances.masks
    assert masks.dtype == torch.bool and masks.shape == (1, 80, 112)
    wrong = (masks[0] != original).float().mean()
    naive = torch.nn.functional.interpolate(
        canvas[None].float(), size=(80, 112), mode='nearest')[0, 0] >= 0.5
    assert wrong < 0.01 < (naive != original).float().mean()
    assert tuple(s.ori_shape) == (80, 112) and s.scale_factor == (0.5, 0.5)


@pytest.mark.parametrize('keep_grid', [False, True])
def test_the_grid_is_released_after_the_unwarp_and_ratios_stay(keep_grid):
    from zoomdet_mm.models import ZoomDetDataPreprocessor
    s, _, _ = predicted_sample()
    grid = s.zoom_grid
    ZoomDetDataPreprocessor.restore_predictions([s], keep_grid=keep_grid)
    assert ('zoom_grid' in s) == keep_grid
    ratios = s.zoom_gt_ratios
    source = s.gt_instances.bboxes * 0.5
    torch.testing.assert_close(ratios['mask'],
                               grid.magnification([source])[0])
    torch.testing.assert_close(ratios['box'],
                               grid.box_magnification([source])[0])
    assert ratios['mask'][0] > 1.1  # the centre is magnified


# ----------------------------------------------------------------------
# a training sample without annotations (issue 29)
# ----------------------------------------------------------------------
def test_a_training_sample_without_gt_instances_has_no_boxes():
    """A semi-supervised or custom pipeline may pack no ``gt_instances``
    (mmdet's own preprocessor accepts it): under the zoom it trains as an
    image with no boxes, beside a sample with boxes in the same batch."""
    pre = zoom_with(RadialOffsets())
    with_gt = sample(48, 64, [[12., 20., 24., 30.], [30., 30., 40., 40.]])
    bare = DetDataSample(metainfo=dict(img_shape=(48, 64),
                                       ori_shape=(48, 64),
                                       scale_factor=(1.0, 1.0)))
    assert 'gt_instances' not in bare
    images = [torch.randint(0, 256, (3, 48, 64), dtype=torch.uint8)
              for _ in range(2)]
    out = pre({'inputs': images, 'data_samples': [with_gt, bare]},
              training=True)['data_samples']
    empty = out[1].gt_instances
    assert empty.bboxes.shape == (0, 4) and empty.labels.shape == (0, )
    assert empty.labels.dtype == torch.long
    assert out[1].zoom_unseen == 0 and out[1].zoom_ratios.ratios.numel() == 0
    assert len(out[0].gt_instances) == 2
    logged = pre.loss_zoom(out)
    assert torch.isfinite(logged['loss_zoom'])


# ----------------------------------------------------------------------
# the moves between spaces as free functions (the hook, ZoomDet-rb and the
# tools call them without a preprocessor)
# ----------------------------------------------------------------------
def test_the_free_functions_move_a_sample_to_the_canvas_and_back():
    """``set_canvas_meta`` + ``samples_to_canvas`` put a sample's GT on the
    canvas by the grid; ``predictions_to_original`` brings boxes predicted
    there back to original pixels through the source's ``scale_factor``
    and restores the source metainfo; the preprocessor's own
    ``restore_predictions`` is that function."""
    from zoomdet_mm.models import ZoomDetDataPreprocessor
    from zoomdet_mm.models.data_preprocessors import (predictions_to_original,
                                                      samples_to_canvas,
                                                      set_canvas_meta)
    from zoomdet_mm.models.data_preprocessors.instances import InstanceZoom
    from zoomdet_mm.structures import ZoomGrid
    assert ZoomDetDataPreprocessor.restore_predictions is \
        predictions_to_original
    src, canvas = (48, 64), (40, 56)
    offsets = RadialOffsets()(torch.zeros(1, 3, *canvas))
    grid = ZoomGrid.from_offsets(offsets, src, canvas)
    original = torch.tensor([[24., 40., 48., 60.], [60., 60., 80., 80.]])
    s = DetDataSample(metainfo=dict(img_shape=src, ori_shape=(96, 128),
                                    scale_factor=(0.5, 0.5)))
    s.gt_instances = InstanceData(bboxes=original * 0.5,
                                  labels=torch.zeros(2, dtype=torch.long))
    set_canvas_meta([s], [canvas], canvas, pad_size_divisor=1)
    assert s.img_shape == canvas and s.scale_factor == (1.0, 1.0)
    assert s.zoom_source_meta['ori_shape'] == (96, 128)
    samples_to_canvas(grid, [s], True,
                      InstanceZoom(MODELS.build(dict(type='ZoomLoss')),
                                   box_transform='exact'))
    on_canvas = grid.to_zoomed([original * 0.5], mode='exact')[0]
    assert torch.equal(s.gt_instances.bboxes, on_canvas)
    assert s.zoom_ratios.ratios.numel() == 2
    s.pred_instances = InstanceData(bboxes=on_canvas.clone(),
                                    scores=torch.ones(2),
                                    labels=torch.zeros(2, dtype=torch.long))
    s.gt_instances.bboxes = original  # a test pipeline's GT: original px
    predictions_to_original([s])
    torch.testing.assert_close(s.pred_instances.bboxes, original,
                               atol=0.05, rtol=0)
    assert s.ori_shape == (96, 128) and s.scale_factor == (0.5, 0.5)
    assert 'zoom_grid' not in s and s.zoom_gt_ratios['box'].shape == (2, )
