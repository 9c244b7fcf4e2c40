"""ZoomResize: keep a high-resolution source for the zoom to sample from."""
from typing import Optional, Tuple

import cv2
import mmcv
import numpy as np
from mmdet.datasets.transforms import Resize
from mmdet.registry import TRANSFORMS

Size = Tuple[int, int]


@TRANSFORMS.register_module()
class ZoomResize(Resize):
    """Resize to a *source* larger than the detector canvas.

    The canvas (what the detector sees, ``zoom_canvas_shape``) is the size
    ``Resize(scale, keep_ratio)`` would give; the image itself is resized to
    the source: the original size, shrunk to fit ``max_source_scale`` when
    larger, and never smaller than the canvas. ``ZoomDetDataPreprocessor``
    then samples the canvas from this source, so magnified regions show
    real detail, as in the authors' code. Boxes, masks and ``scale_factor``
    follow the source. Add ``'zoom_canvas_shape'`` to ``PackDetInputs``'s
    ``meta_keys``.

    The source is handed on channel-planar: ``results['img']`` is still an
    ``(h, w, C)`` array, a view of ``(C, h, w)`` memory
    (``channel_planar``), which ``PackDetInputs`` packs without copying:
    transposing a large contiguous source would be most of the pipeline's
    time.
    Transforms after this one see the same pixels; OpenCV copies such a
    view to its own layout where it needs to.

    Args:
        scale: the canvas scale ``(w, h)``, as ``Resize``'s.
        max_source_scale: the largest source ``(w, h)``; ``None`` keeps the
            original resolution.
        keep_ratio: as ``Resize``'s, for the canvas and the source alike.
        **kwargs: other ``Resize`` arguments.
    """

    def __init__(self, scale, max_source_scale: Optional[Size] = None,
                 keep_ratio: bool = True, **kwargs) -> None:
        super().__init__(scale=scale, keep_ratio=keep_ratio, **kwargs)
        self.max_source_scale = max_source_scale

    def _fit(self, size: Size, scale: Size) -> Size:
        return mmcv.rescale_size(size, scale) if self.keep_ratio else scale

    def source_and_canvas(self, width: int, height: int) -> Tuple[Size, Size]:
        """``((w, h) of the source, (w, h) of the canvas)`` for an image."""
        canvas = self._fit((width, height), self.scale)
        source = (width, height)
        if self.max_source_scale is not None:
            fitted = self._fit(source, self.max_source_scale)
            if fitted[0] < width or fitted[1] < height:
                source = fitted
        if source[0] < canvas[0] or source[1] < canvas[1]:
            source = canvas
        return source, canvas

    def transform(self, results: dict) -> dict:
        height, width = results['img'].shape[:2]
        source, canvas = self.source_and_canvas(width, height)
        results['scale'] = source
        if source == (width, height):
            # the frame is the source: no resampling and no 9x copy
            results.update(img_shape=(height, width),
                           scale_factor=(1.0, 1.0),
                           keep_ratio=self.keep_ratio)
        else:
            self._resize_img(results)
        self._resize_bboxes(results)
        self._resize_masks(results)
        self._resize_seg(results)
        self._record_homography_matrix(results)
        results['img'] = channel_planar(results['img'])
        results['zoom_canvas_shape'] = (canvas[1], canvas[0])
        return results

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(scale={self.scale}, '
                f'max_source_scale={self.max_source_scale}, '
                f'keep_ratio={self.keep_ratio})')


def channel_planar(image: np.ndarray) -> np.ndarray:
    """An ``(h, w, C)`` image -> the same pixels as an ``(h, w, C)`` view of
    ``(C, h, w)`` contiguous memory (``image`` itself if it already is, or
    has no channel axis): what ``PackDetInputs`` turns into a ``(C, h, w)``
    tensor without a copy."""
    if image.ndim != 3 or image.transpose(2, 0, 1).flags.c_contiguous:
        return image
    planes = np.empty((image.shape[2],) + image.shape[:2], image.dtype)
    if image.shape[2] <= 4:  # OpenCV's SIMD split; it writes into planes
        cv2.split(np.ascontiguousarray(image), list(planes))
    else:
        planes[...] = image.transpose(2, 0, 1)
    return planes.transpose(1, 2, 0)
