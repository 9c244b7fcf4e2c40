"""ZoomResize: the source kept for the zoom and the canvas it records;
PackZoomDetInputs: the zoom generator's input computed when packing."""
import numpy as np
import pytest
import torch
from mmdet.datasets.transforms import PackDetInputs, RandomFlip, Resize
from mmdet.structures.bbox import HorizontalBoxes

import zoomdet_mm  # noqa: F401  (registers ZoomResize)
from zoomdet_mm.datasets.transforms import (PackZoomDetInputs, ZoomResize,
                                            channel_planar)


def frame(height: int, width: int) -> dict:
    rng = np.random.default_rng(0)
    return dict(img=rng.integers(0, 256, (height, width, 3), np.uint8),
                img_shape=(height, width), ori_shape=(height, width),
                gt_bboxes=HorizontalBoxes(np.array(
                    [[10., 20., 50., 60.], [100., 5., 140., 90.]],
                    np.float32)))


@pytest.mark.parametrize('size,source', [
    ((300, 400), (300, 400)),    # kept as it is: within max, above canvas
    ((600, 800), (450, 600)),    # shrunk to max_source_scale
    ((60, 80), (96, 128)),       # grown to the canvas
])
def test_source_is_what_resize_to_it_gives(size, source):
    """Image, boxes and scale factor are those of mmdet's Resize to the
    source; the canvas is Resize's to ``scale``."""
    transform = ZoomResize(scale=(128, 96), max_source_scale=(600, 450))
    results = frame(*size)
    original = results['img']
    got = transform(results)
    h, w = source
    want = Resize(scale=(w, h), keep_ratio=True)(frame(*size))
    assert got['img'].shape[:2] == got['img_shape'] == (h, w)
    np.testing.assert_array_equal(got['img'], want['img'])
    np.testing.assert_allclose(got['scale_factor'], want['scale_factor'])
    np.testing.assert_allclose(got['gt_bboxes'].numpy(),
                               want['gt_bboxes'].numpy())
    assert got['zoom_canvas_shape'] == Resize(scale=(128, 96),
                                              keep_ratio=True)(
        frame(*size))['img_shape']
    if size == source:  # the frame's own pixels, laid out in planes
        np.testing.assert_array_equal(got['img'], original)


@pytest.mark.parametrize('flip', [False, True])
def test_source_packs_without_a_copy(flip):
    """``PackDetInputs`` turns the planar source into the (C, h, w) tensor it
    would make of the usual frame, sharing its memory when nothing moved
    it, and of a flipped frame the flipped tensor."""
    results = frame(300, 400)
    original = results['img'].copy()
    results = ZoomResize(scale=(128, 96))(results)
    planes = results['img']
    if flip:
        results = RandomFlip(prob=1.0)(results)
        original = original[:, ::-1]
    packed = PackDetInputs(meta_keys=('img_shape',))(results)['inputs']
    want = torch.from_numpy(np.ascontiguousarray(original)).permute(2, 0, 1)
    assert packed.is_contiguous() and torch.equal(packed, want)
    if not flip:
        assert packed.data_ptr() == planes.__array_interface__['data'][0]


@pytest.mark.parametrize('channels', [1, 3, 4, 6])
def test_channel_planar(channels):
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (5, 7, channels), np.uint8)
    planar = channel_planar(image)
    np.testing.assert_array_equal(planar, image)
    assert planar.transpose(2, 0, 1).flags.c_contiguous
    assert channel_planar(planar) is planar
    strided = image[:, ::-1].astype(np.float32)  # a view, another dtype
    np.testing.assert_array_equal(channel_planar(strided), strided)
    grey = image[..., 0]
    assert channel_planar(grey) is grey


def zoom_packed(size, mode: str, flip: bool, downsample: float = 2.0,
                pack: str = 'PackZoomDetInputs') -> dict:
    """A ``size`` frame through ``ZoomResize`` (canvas 128 x 96, the frame
    kept as the source), a flip or none, and ``pack``."""
    results = ZoomResize(scale=(128, 96), max_source_scale=(600, 450))(
        frame(*size))
    results = RandomFlip(prob=float(flip))(results)
    meta_keys = ('img_shape', 'flip', 'flip_direction', 'zoom_canvas_shape')
    if pack == 'PackDetInputs':
        return PackDetInputs(meta_keys=meta_keys)(results)
    return PackZoomDetInputs(offset_input=mode, downsample=downsample,
                             meta_keys=meta_keys)(results)


@pytest.mark.parametrize('mode', ['area', 'area_range'])
@pytest.mark.parametrize('flip', [False, True])
@pytest.mark.parametrize('size', [
    (288, 384),  # 6 x 6 footprints: the rows-then-columns sums
    (300, 400),  # 6.25 x 6.25: adaptive pooling's windows
    (97, 131),   # a source grown to the canvas, a 2 px small side
])
def test_packed_offset_input_is_the_preprocessors(mode, flip, size):
    """What ``PackZoomDetInputs`` computes in the data worker is bitwise
    the preprocessor's input of the packed image (the flipped one after a
    flip), computed from its float cast (``packed=None``)."""
    from zoomdet_mm.models.data_preprocessors.offset_input import (
        resample_offset_input, small_shape)
    out = zoom_packed(size, mode, flip)
    image, sample = out['inputs'], out['data_samples']
    field = sample.zoom_offset_input
    assert field.metainfo == dict(offset_input=mode, downsample=2.0)
    small = small_shape(sample.zoom_canvas_shape, 2.0)
    assert field.mean.shape == (3,) + small
    assert field.mean.dtype == torch.float32
    if mode == 'area_range':
        assert field.range.dtype == torch.uint8  # a quarter of the bytes
        assert field.range.shape == (3,) + small
    else:
        assert 'range' not in field
    source = image[None].float()
    want = resample_offset_input(source, [sample.img_shape], [small], small,
                                 mode)
    got = resample_offset_input(source, [sample.img_shape], [small], small,
                                mode, given=[(field.mean, field.get('range'))])
    assert torch.equal(got, want)
    # and the input is the flipped frame's, not the frame's
    other = zoom_packed(size, mode, not flip)['data_samples'].zoom_offset_input
    torch.testing.assert_close(field.mean, other.mean.flip(-1))
    assert not torch.equal(field.mean, other.mean)
    # the image itself is packed as PackDetInputs packs it
    assert torch.equal(image, zoom_packed(size, mode, flip,
                                          pack='PackDetInputs')['inputs'])


def test_packed_offset_input_rejects_what_it_cannot_compute():
    with pytest.raises(ValueError, match="'point'"):
        PackZoomDetInputs(offset_input='point')
    with pytest.raises(ValueError, match='img_shape'):
        PackZoomDetInputs(meta_keys=('img_id', 'zoom_canvas_shape'))
    with pytest.raises(ValueError, match='downsample'):
        PackZoomDetInputs(downsample=0.5)
