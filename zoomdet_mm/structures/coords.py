"""Pixel <-> normalised coordinates, the one conversion used everywhere.

Continuous pixel coordinates follow mmdet: pixel ``i`` covers ``[i, i + 1)``
and its centre is ``i + 0.5``. Normalised coordinates follow
``F.grid_sample(..., align_corners=False)``: ``-1`` is the left (top) edge of
the first pixel and ``+1`` the right (bottom) edge of the last one, so
``size`` pixels span ``[-1, 1]``.
"""
from typing import Union

from torch import Tensor

Size = Union[int, float, Tensor]


def pixel_to_normalized(coords: Tensor, size: Size) -> Tensor:
    """Continuous pixel coordinates in ``[0, size]`` -> ``[-1, 1]``."""
    # one new tensor, not two: this runs on every grid before each warp
    return (coords * (2.0 / size)).sub_(1.0)


def normalized_to_pixel(coords: Tensor, size: Size) -> Tensor:
    """``[-1, 1]`` -> continuous pixel coordinates in ``[0, size]``."""
    return (coords + 1.0) * (size / 2.0)
