"""ZoomResize: keep a high-resolution source for the zoom to sample from;
PackZoomDetInputs: pack it with the zoom generator's input, computed in the
data workers."""
from typing import Optional, Sequence, Tuple

import cv2
import mmcv
import numpy as np
import torch
from mmdet.datasets.transforms import PackDetInputs, Resize
from mmdet.registry import TRANSFORMS
from mmengine.structures import PixelData

from ..structures.footprints import (area_downsample, footprint_range,
                                     small_shape)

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


#: The offset inputs a data worker can compute (``'point'``, a bilinear
#: resize, is sampled from the padded batch by the preprocessor).
WORKER_OFFSET_INPUTS = ('area', 'area_range')


@TRANSFORMS.register_module()
class PackZoomDetInputs(PackDetInputs):
    """``PackDetInputs``, plus the zoom generator's input of the packed
    image, computed here in the data workers from the uint8 frame.

    ``ZoomDetDataPreprocessor`` otherwise makes this input in the main
    process from the float batch, each pixel of the generator's input
    summarising a footprint of up to ``(source / canvas * downsample)^2``
    source pixels; here the small result alone crosses to it. The values
    are bitwise the preprocessor's (the same filters,
    ``zoomdet_mm.structures.footprints``; sums of uint8 values in float32
    are exact). Being the packing step it is last in the pipeline, so the
    input describes the image as packed: after every resize and flip.

    Each data sample gets ``zoom_offset_input``, a ``PixelData`` with
    ``mean`` (``(C, h, w)`` float32, raw pixel values) and for
    ``'area_range'`` ``range`` (``(C, h, w)``, per channel max - min over
    the footprint; uint8 for a uint8 image), ``(h, w) =
    small_shape(canvas, downsample)``, and its ``offset_input`` /
    ``downsample`` as metainfo, which the preprocessor checks against its
    own. The canvas is the packed ``zoom_canvas_shape``, else
    ``img_shape`` (the preprocessor's rule); the footprint covers the
    valid ``img_shape`` of the image, in its channel order (the
    preprocessor converts and normalises it).

    Args:
        offset_input: ``'area'`` or ``'area_range'``, as the model's
            ``ZoomDetDataPreprocessor(offset_input=...)``.
        downsample: as the model's ``ZoomDetDataPreprocessor(downsample=
            ...)``.
        meta_keys: as ``PackDetInputs``'s; must keep ``'img_shape'``.
    """

    def __init__(self, offset_input: str = 'area', downsample: float = 2.0,
                 meta_keys: Sequence[str] = (
                     'img_id', 'img_path', 'ori_shape', 'img_shape',
                     'scale_factor', 'flip', 'flip_direction')) -> None:
        super().__init__(meta_keys=meta_keys)
        if offset_input not in WORKER_OFFSET_INPUTS:
            raise ValueError(
                f'PackZoomDetInputs computes offset_input '
                f'{WORKER_OFFSET_INPUTS}, not {offset_input!r}: '
                "ZoomDetDataPreprocessor samples 'point' from the batch "
                "itself (pack with PackDetInputs)")
        if downsample < 1:
            raise ValueError(f'PackZoomDetInputs downsample must be >= 1, '
                             f'got {downsample}')
        if 'img_shape' not in meta_keys:
            raise ValueError("PackZoomDetInputs needs 'img_shape' in its "
                             'meta_keys (the valid image it filters)')
        self.offset_input = offset_input
        self.downsample = float(downsample)

    def transform(self, results: dict) -> dict:
        packed = super().transform(results)
        image, sample = packed['inputs'], packed['data_samples']
        hs, ws = sample.img_shape[:2]
        canvas = sample.metainfo.get('zoom_canvas_shape', (hs, ws))
        size = small_shape(tuple(canvas[:2]), self.downsample)
        source = image[None, :, :hs, :ws]
        fields = dict(mean=area_downsample(source, size)[0])
        if self.offset_input == 'area_range':
            spread = footprint_range(source, size)[0]
            # a range of uint8 values is one: a quarter of the bytes to
            # cross to the main process, cast back exactly there
            fields['range'] = (spread.to(torch.uint8)
                               if image.dtype == torch.uint8 else spread)
        sample.zoom_offset_input = PixelData(
            metainfo=dict(offset_input=self.offset_input,
                          downsample=self.downsample), **fields)
        return packed

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(offset_input='
                f'{self.offset_input!r}, downsample={self.downsample}, '
                f'meta_keys={self.meta_keys})')
