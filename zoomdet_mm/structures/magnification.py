"""Zoom ratios of boxes and pixels, relative to the uniform resize.

Three measures, each 1.0 under the uniform resize:

* ``magnification`` (paper eq. 9): the differentiable share of canvas
  pixels that sample a box, what the zoom loss (``zoom_loss``) trains;
* ``box_magnification`` (the paper's ZR metric): the area of the
  transformed box, from its two corners only;
* ``pixel_magnification``: the local area magnification at each canvas
  pixel, for pictures of a zoom.

``ZoomFrame.zoom_ratios`` gives the first two for boxes in original-image
pixels (the metric's and the logs' view).
"""
import math
from typing import TYPE_CHECKING, List, Optional, Sequence, Tuple

import torch
from torch import Tensor

from .boxes import box_area, clip_and_hold
from .grid_layout import check_boxes
from .grid_search import Search, increasing_lattice, lattice_search

if TYPE_CHECKING:
    from .zoom_grid import ZoomGrid


def centre_search(points: Tensor,
                  axes: Optional[Tuple[Tensor, Tensor]]) -> Search:
    """The block bounds of one image's ``(h, w, 2)`` mapped pixel centres
    (the windows of ``magnification``): two binary searches where its
    ``(w,)`` and ``(h,)`` axes are given and increasing."""
    separable = None if axes is None else increasing_lattice(*axes)
    return separable or lattice_search(points)


def magnification(grid: 'ZoomGrid', boxes: Sequence[Tensor],
                  min_size: float) -> List[Tensor]:
    """``ZoomGrid.magnification``: per image, ``(N_i,)`` zoom ratios of
    ``(N_i, 4)`` source boxes, differentiable w.r.t. the grid.

    ``m_i = sum(a_i') / sum(a_i)``: the box mask ``a_i`` is sampled at every
    canvas pixel's source position (``a_i'(x) = a_i(T(x))``), summed, and
    divided by the box area in canvas pixels under the plain resize.
    ``a_i`` is the box mask bilinearly interpolated at the canvas
    resolution: the fraction of a uniform canvas pixel's footprint (``k_x
    x k_y`` source pixels) centred at ``(u, v)`` that lies in the box. This
    is exactly the bilinear sampling of the binary mask on a lattice of
    spacing ``k`` aligned to the box edges, so the gradient w.r.t. the grid
    (hence the offsets) is that of eq. 11-14, nonzero in a ``k``-wide band
    around the box edges, and a uniform grid gives ``m_i = 1`` exactly (for
    ``k = 1`` and integer boxes it *is* ``grid_sample`` of the pixel mask).

    Only canvas pixels that can map into the box are visited (windows from
    ``ZoomGrid.centre_pyramid``), so time and memory grow with the boxes'
    zoomed areas, not with ``N x H x W``.
    """
    check_boxes(grid, boxes)
    return [_image_magnification(grid, i, b, min_size)
            for i, b in enumerate(boxes)]


def _image_magnification(grid: 'ZoomGrid', index: int, boxes: Tensor,
                         min_size: float) -> Tensor:
    (hs, ws), _ = grid.src_shapes[index], grid.out_shapes[index]
    kx, ky = grid.uniform_scale(index)
    boxes = clip_and_hold(boxes.to(grid.grid.dtype), hs, ws, min_size)
    n = boxes.shape[0]
    support = boxes + boxes.new_tensor([-kx, -ky, kx, ky]) / 2
    owner, pixel = grid.centre_pyramid(index).covered(support)
    w = grid.out_shapes[index][1]
    flat = pixel // w * grid.grid.shape[2] + pixel % w
    # gathered from the batch grid itself: one gradient buffer
    uv = grid.grid[index].reshape(-1, 2).index_select(0, flat)
    b = boxes.index_select(0, owner)
    cover_x = (torch.minimum(uv[:, 0] + kx / 2, b[:, 2])
               - torch.maximum(uv[:, 0] - kx / 2, b[:, 0])).clamp(min=0)
    cover_y = (torch.minimum(uv[:, 1] + ky / 2, b[:, 3])
               - torch.maximum(uv[:, 1] - ky / 2, b[:, 1])).clamp(min=0)
    zoomed_area = cover_x.new_zeros(n).index_add(0, owner, cover_x * cover_y)
    # Each canvas pixel adds the part of its uniform footprint inside
    # the box, so both sums are in source pixels^2 and uniform gives 1.
    return zoomed_area / box_area(boxes)


def box_magnification(grid: 'ZoomGrid', boxes: Sequence[Tensor],
                      mode: str) -> List[Tensor]:
    """``ZoomGrid.box_magnification``: per image, ``(N_i,)`` area of each
    box under ``to_zoomed(mode)`` times the uniform scale's pixel area,
    over its source area (boxes clipped, held at one source pixel)."""
    check_boxes(grid, boxes)
    held = [clip_and_hold(b.detach().to(grid.grid.dtype), h, w, 1.0)
            for b, (h, w) in zip(boxes, grid.src_shapes)]
    zoomed = grid.to_zoomed(held, mode=mode, min_size=0.0)
    return [box_area(z) * math.prod(grid.uniform_scale(i)) / box_area(b)
            for i, (b, z) in enumerate(zip(held, zoomed))]


def pixel_magnification(points: Tensor,
                        uniform_scale: Tuple[float, float]) -> Tensor:
    """``(h, w)`` local area magnification of one image's ``(h, w, 2)``
    mapped canvas pixel centres: ``k_x k_y / |det dT/dx|``, central
    differences of the grid, ``(k_x, k_y)`` the uniform scale."""
    g = points.detach()
    du_dy, du_dx = torch.gradient(g[..., 0])
    dv_dy, dv_dx = torch.gradient(g[..., 1])
    det = (du_dx * dv_dy - du_dy * dv_dx).abs()
    kx, ky = uniform_scale
    return (kx * ky) / det.clamp(min=1e-12)



def folded_share(points: Tensor) -> float:
    """Share of one image's ``(h, w, 2)`` mapped canvas pixel centres
    whose forward differences have ``det dT/dx <= 0``: where the canvas
    shows the source mirrored or twice (a free offset field can fold; a
    separable one cannot)."""
    g = points.detach().double()
    along_x = g[:-1, 1:] - g[:-1, :-1]
    along_y = g[1:, :-1] - g[:-1, :-1]
    det = (along_x[..., 0] * along_y[..., 1]
           - along_x[..., 1] * along_y[..., 0])
    return float((det <= 0).double().mean())
