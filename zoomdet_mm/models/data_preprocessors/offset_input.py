"""The zoom generator's input: a small uniform copy of the source batch.

The filters that make it (``offset_input``): ``'area'``, each pixel the mean
of its footprint in the source; ``'area_range'``, that mean and then per
channel the range (max - min) over the same footprint; ``'point'``, bilinear
at the pixel centres (a plain resize). Normalisation is the preprocessor's
(``SourceBatchPreprocessor``); these functions return raw pixel values.
"""
from typing import List, Optional, Sequence, Tuple

import torch.nn as nn
from torch import Tensor

from ...structures import ZoomGrid
# the filters live in the core, where the data workers' transform
# (PackZoomDetInputs) reads them too
from ...structures.footprints import (area_downsample, footprint_range,
                                      small_shape)

Shape = Tuple[int, int]

#: What the zoom generator's input can be (``offset_input``).
OFFSET_INPUTS = ('area', 'area_range', 'point')


def small_shapes(canvas_shapes: Sequence[Shape],
                 downsample: float) -> List[Shape]:
    """The valid extent of each image in the generator's input."""
    return [small_shape(s, downsample) for s in canvas_shapes]


def resample_offset_input(inputs: Tensor, src_shapes: Sequence[Shape],
                          small: Sequence[Shape], small_pad: Shape,
                          mode: str,
                          packed: Optional[Sequence[Tensor]] = None,
                          given: Optional[Sequence[Optional[
                              Tuple[Tensor, Optional[Tensor]]]]] = None
                          ) -> Tensor:
    """The raw (un-normalised) generator input of a source batch.

    Args:
        inputs: ``(B, C, H, W)`` raw, padded source batch (float).
        src_shapes: valid source ``(h, w)`` of each image.
        small: valid ``(h, w)`` of each image in the output.
        small_pad: ``(h, w)`` of the padded output.
        mode: one of ``OFFSET_INPUTS``.
        packed: per image, the ``(C, h, w)`` uint8 source ``inputs`` was
            cast from, or None: ``'area_range'`` takes the range of it (the
            same values, from a quarter of the bytes).
        given: per image, ``(mean, range)`` already computed from its
            frame (``PackZoomDetInputs``, in the data workers): ``(C,
            *small[i])`` each, raw, ``range`` None unless
            ``'area_range'``; or None for an image computed here. Not for
            ``'point'``.

    Returns:
        ``(B, C, *small_pad)`` (``(B, 2C, ...)`` for ``'area_range'``: the
        means, then the ranges), zero outside each image's ``small[i]``
        (``'point'``: the grid's own padding).
    """
    if mode == 'point':
        grid = ZoomGrid.uniform(src_shapes, small, small_pad,
                                device=inputs.device)
        return grid.warp(inputs)
    channels = inputs.shape[1]
    ranged = mode == 'area_range'
    out = inputs.new_zeros((inputs.shape[0], channels * (1 + ranged))
                           + tuple(small_pad))
    for i, ((hs, ws), (h, w)) in enumerate(zip(src_shapes, small)):
        if given is not None and given[i] is not None:
            mean, spread = given[i]
            out[i, :channels, :h, :w] = mean
            if ranged:  # copy_ casts a uint8 range exactly
                out[i, channels:, :h, :w] = spread
            continue
        source = inputs[i:i + 1, :, :hs, :ws]
        # a box filter over each pixel's footprint (exact and aligned
        # with the grid's pixel centres for an integer reduction)
        out[i, :channels, :h, :w] = area_downsample(source, (h, w))[0]
        if ranged:
            out[i, channels:, :h, :w] = footprint_range(
                source if packed is None else
                packed[i][None, :, :hs, :ws],
                (h, w))[0]
    return out


def check_input_channels(network: Optional[nn.Module], mode: str,
                         image_channels: int) -> None:
    """Raise, naming the fix, unless ``network`` (the generator's
    ``image_network``) takes what ``mode`` gives: the image's channels,
    twice for ``'area_range'``."""
    expected = image_channels * (2 if mode == 'area_range' else 1)
    given = getattr(network, 'in_channels', None)
    if given is not None and given != expected:
        raise ValueError(
            f"ZoomDetDataPreprocessor(offset_input={mode!r}) gives the "
            f'zoom generator {expected} channels, but its '
            f'{type(network).__name__} takes in_channels={given}: set '
            f'in_channels={expected} in its config')
