"""The chain of one image's frames: original <-> source <-> canvas.

The *original* is the image as loaded (where test annotations and the
returned predictions live), the *source* is the original resized by the
pipeline (``scale_factor``: source pixels per original pixel, per axis), and
the *canvas* is what the detector sees, the source resampled by a
``ZoomGrid``. ``ZoomFrame`` is the one place where coordinates cross the
``scale_factor`` step; the canvas side goes through the grid's own box
transforms.
"""
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import torch
from torch import Tensor

from .zoom_grid import ZoomGrid

Shape = Tuple[int, int]


@dataclass(frozen=True, eq=False)
class ZoomFrame:
    """One image's original, source and (with a grid) canvas frames.

    Attributes:
        scale_factor: ``(sx, sy)``, source pixels per original pixel
            (mmdet's ``scale_factor``); stored as Python floats.
        ori_shape: ``(h, w)`` of the original image, or None.
        grid: a one-image ``ZoomGrid`` from the canvas to the source, or
            None where only the original <-> source step is needed.
    """

    scale_factor: Tuple[float, float] = (1.0, 1.0)
    ori_shape: Optional[Shape] = None
    grid: Optional[ZoomGrid] = None

    def __post_init__(self) -> None:
        if len(self.scale_factor) != 2:
            raise ValueError('ZoomFrame scale_factor must be (sx, sy), got '
                             f'{self.scale_factor!r}')
        sx, sy = (float(s) for s in self.scale_factor)
        if not (sx > 0 and sy > 0):
            raise ValueError('ZoomFrame scale_factor must be positive, got '
                             f'{self.scale_factor!r}')
        object.__setattr__(self, 'scale_factor', (sx, sy))
        if self.ori_shape is not None:
            object.__setattr__(self, 'ori_shape',
                               tuple(int(s) for s in self.ori_shape[:2]))
        if self.grid is not None and len(self.grid) != 1:
            raise ValueError("ZoomFrame holds one image's grid, got a batch "
                             f'of {len(self.grid)}: pass grid[i]')

    @classmethod
    def of_meta(cls, meta: dict,
                grid: Optional[ZoomGrid] = None) -> 'ZoomFrame':
        """The frame of an mmdet metainfo dict (its ``scale_factor``,
        ``(1, 1)`` when absent, and ``ori_shape``)."""
        ori_shape = meta.get('ori_shape')
        return cls(tuple(meta.get('scale_factor', (1.0, 1.0))),
                   None if ori_shape is None else tuple(ori_shape)[:2], grid)

    @property
    def original_shape(self) -> Shape:
        """``ori_shape``, or without one the grid's source shape (an image
        the pipeline did not resize)."""
        if self.ori_shape is not None:
            return self.ori_shape
        return tuple(self._one_grid().src_shapes[0])

    def _factors(self, coords: Tensor) -> Tensor:
        """``(sx, sy)`` repeated over the last dim of ``coords`` (x, y
        pairs), in its dtype and device."""
        pairs, odd = divmod(coords.shape[-1], 2)
        if odd or not pairs:
            raise ValueError('ZoomFrame maps (..., 2k) x, y coordinates '
                             '(points, sizes or xyxy boxes), got shape '
                             f'{tuple(coords.shape)}')
        return coords.new_tensor(list(self.scale_factor) * pairs)

    def to_original(self, coords: Tensor) -> Tensor:
        """``(..., 2k)`` source coordinates (x, y pairs: points, sizes,
        xyxy boxes) -> original pixels, divided by ``scale_factor``; dtype
        kept."""
        return coords / self._factors(coords)

    def from_original(self, coords: Tensor) -> Tensor:
        """``(..., 2k)`` original coordinates -> source pixels, times
        ``scale_factor``; dtype kept (the inverse of ``to_original``)."""
        return coords * self._factors(coords)

    # the canvas side: through the grid ---------------------------------
    def _one_grid(self) -> ZoomGrid:
        if self.grid is None:
            raise ValueError('this ZoomFrame has no grid: build it with '
                             'the image\'s one-image ZoomGrid to reach the '
                             'canvas')
        return self.grid

    def canvas_to_original(self, boxes: Tensor) -> Tensor:
        """``(N, 4)`` xyxy canvas boxes -> original pixels
        (``ZoomGrid.to_source``, then ``to_original``), in the grid's
        dtype."""
        return self.to_original(self._one_grid().to_source([boxes])[0])

    def original_to_canvas(self, boxes: Tensor,
                           mode: str = 'nearest') -> Tensor:
        """``(N, 4)`` xyxy original boxes -> canvas pixels
        (``from_original``, then ``ZoomGrid.to_zoomed`` by ``mode``)."""
        grid = self._one_grid()
        source = self.from_original(boxes).to(grid.grid.device)
        return grid.to_zoomed([source], mode=mode)[0]

    def zoom_ratios(self, boxes: Tensor) -> Dict[str, Tensor]:
        """Both zoom ratios of ``(N, 4)`` xyxy boxes in original pixels:
        ``mask`` (``ZoomGrid.magnification``, eq. 9) and ``box``
        (``ZoomGrid.box_magnification``, the paper's ZR), ``(N,)`` each,
        on the CPU, without gradient."""
        grid = self._one_grid()
        source = self.from_original(boxes.to(grid.grid.device,
                                             torch.float32))
        with torch.no_grad():
            return dict(mask=grid.magnification([source])[0].cpu(),
                        box=grid.box_magnification([source])[0].cpu())

