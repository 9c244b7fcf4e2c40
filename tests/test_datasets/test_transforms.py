"""ZoomResize: the source kept for the zoom and the canvas it records."""
import numpy as np
import pytest
from mmdet.datasets.transforms import Resize
from mmdet.structures.bbox import HorizontalBoxes

import zoomdet_mm  # noqa: F401  (registers ZoomResize)
from zoomdet_mm.datasets.transforms import ZoomResize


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
    if size == source:  # the frame itself, not a copy
        assert got['img'] is original
