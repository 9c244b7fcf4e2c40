"""ZoomResize: the source kept for the zoom and the canvas it records."""
import numpy as np
import pytest
import torch
from mmdet.datasets.transforms import PackDetInputs, RandomFlip, Resize
from mmdet.structures.bbox import HorizontalBoxes

import zoomdet_mm  # noqa: F401  (registers ZoomResize)
from zoomdet_mm.datasets.transforms import ZoomResize, channel_planar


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
