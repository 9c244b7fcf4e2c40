"""Footprint filters: a small uniform copy of an image, each output pixel
summarising its footprint (the source pixels it covers).

Shared by the preprocessor (the zoom generator's input from the batch) and
the ``PackZoomDetInputs`` transform (the same input from each uint8 frame,
in the data workers): one implementation, so both give the same values.
"""
import math
from typing import Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

Shape = Tuple[int, int]


def small_shape(shape: Shape, downsample: float) -> Shape:
    """``(h, w)`` on the canvas -> on the generator's input, at least 2 x 2
    (the grid's smallest output)."""
    h, w = shape
    return (max(2, math.ceil(h / downsample)),
            max(2, math.ceil(w / downsample)))


def area_downsample(image: Tensor, size: Shape) -> Tensor:
    """``(1, C, H, W)`` float or uint8 -> ``(1, C, *size)`` float, each
    output pixel the mean of its footprint (the adaptive pooling's
    windows). For an integer reduction the footprint's rows are summed
    first, then its columns (cheaper on CPU than ``avg_pool2d``); of
    integer pixel values (uint8, or a float cast of it) every partial sum
    is an exact integer below 2**24, so a uint8 image and its float cast
    give bitwise the same means. A uint8 image is summed in float32
    without a full-size float copy."""
    (hs, ws), (h, w) = image.shape[-2:], size
    if hs % h or ws % w:
        image = image if image.is_floating_point() else image.float()
        return F.adaptive_avg_pool2d(image, size)
    kh, kw = hs // h, ws // w
    dtype = image.dtype if image.is_floating_point() else torch.float32
    rows = image.unflatten(2, (h, kh)).sum(dim=3, dtype=dtype)
    return rows.unflatten(3, (w, kw)).sum(dim=4).div_(kh * kw)


def footprint_range(image: Tensor, size: Shape) -> Tensor:
    """``(1, C, H, W)`` float or uint8 -> ``(1, C, *size)`` float: per
    channel, max - min over each output pixel's footprint
    (``area_downsample``'s windows). For an integer reduction the rows of
    a footprint are reduced first, a reduction over whole contiguous rows
    (cheaper on CPU than ``max_pool2d`` or the width first), in uint8 for
    a uint8 image (exact: max >= min, the difference cannot wrap)."""
    (hs, ws), (h, w) = image.shape[-2:], size
    if hs % h or ws % w:
        image = image if image.is_floating_point() else image.float()
        return (F.adaptive_max_pool2d(image, size)
                + F.adaptive_max_pool2d(-image, size))
    kh, kw = hs // h, ws // w
    rows = image.unflatten(2, (h, kh))  # a view, even of a padded batch
    high = rows.amax(dim=3).unflatten(3, (w, kw)).amax(dim=4)
    low = rows.amin(dim=3).unflatten(3, (w, kw)).amin(dim=4)
    spread = high.sub_(low)
    return spread if spread.is_floating_point() else spread.float()
