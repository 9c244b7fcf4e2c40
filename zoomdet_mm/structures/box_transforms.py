"""Points and boxes through a grid, both ways (paper sec. 3.5).

Zoomed -> source is the grid itself: bilinear between canvas pixel
centres, extended linearly beyond the outermost ones (``points_to_source``;
boxes: ``to_source``, "the nearest neighbor search is saved").

Source -> zoomed is the corner-aligned transform (paper eq. 15-17): a
source point goes to the canvas pixel *corner* whose mapped position is
nearest (``nearest_corner``), its lookup table being the grid on the
lattice of pixel corners (``corner_lattice``), so the identity and integer
scales map boxes exactly. ``mode='exact'`` then refines that corner to the
sub-pixel preimage under the piecewise-bilinear map (``invert_separable``:
one binary search per axis of a separable grid; ``invert_bilinear``:
Newton in the cells around the corner), keeping the corner where no cell
contains the point.
"""
from typing import TYPE_CHECKING, List, Optional, Sequence, Tuple

import torch
from torch import Tensor

from .boxes import clip_and_hold
from .grid_layout import check_boxes
from .grid_search import (Search, SeparableLattice, increasing_lattice,
                          lattice_search)

if TYPE_CHECKING:
    from .zoom_grid import ZoomGrid


def _extend(edge: Tensor, inner: Tensor) -> Tensor:
    """Linear extension half a cell beyond ``edge``, away from ``inner``
    (written so that ``edge == inner`` gives ``edge`` exactly)."""
    return edge + 0.5 * (edge - inner)


def _lattice_1d(centres: Tensor) -> Tensor:
    """``(n, 2)`` values at pixel centres -> ``(n + 1, 2)`` at the pixel
    boundaries of the piecewise-linear, linearly extended line."""
    return torch.cat([_extend(centres[:1], centres[1:2]),
                      (centres[:-1] + centres[1:]) / 2,
                      _extend(centres[-1:], centres[-2:-1])])


def corner_lattice(points: Tensor) -> Tensor:
    """``(h, w, 2)`` source positions of one image's canvas pixel centres
    -> ``(h + 1, w + 1, 2)`` at its pixel corners ``(j, i)``: the
    piecewise-bilinear map at the lattice of pixel boundaries, extended
    linearly at the border (not differentiable)."""
    g = points.detach()
    h, w = g.shape[:2]
    out = g.new_empty(h + 1, w + 1, 2)
    # interior corners: the mean of the four centres around them,
    # summed in diagonal pairs so that a separable grid gives exactly
    # separable corners (each pair is then a + b of one axis)
    torch.add(g[:-1, :-1], g[1:, 1:], out=out[1:h, 1:w])
    out[1:h, 1:w].add_(g[1:, :-1] + g[:-1, 1:]).mul_(0.25)
    # border corners: the linear extension half a cell outward
    out[0] = _extend(_lattice_1d(g[0]), _lattice_1d(g[1]))
    out[h] = _extend(_lattice_1d(g[h - 1]), _lattice_1d(g[h - 2]))
    out[:, 0] = _extend(_lattice_1d(g[:, 0]), _lattice_1d(g[:, 1]))
    out[:, w] = _extend(_lattice_1d(g[:, w - 1]), _lattice_1d(g[:, w - 2]))
    return out


def corner_search(points: Tensor,
                  axes: Optional[Tuple[Tensor, Tensor]]) -> Search:
    """The nearest-neighbour search over ``corner_lattice(points)``.

    Args:
        points: ``(h, w, 2)`` mapped centres of one image's valid canvas.
        axes: its ``(w,)`` column ``u`` and ``(h,)`` row ``v`` where the
            grid is separable, else None. A separable grid's corners are
            separable: the lattice of each axis's centres (the values
            ``corner_lattice`` gives, exactly), searched without building
            the corner lattice where both are increasing.
    """
    separable = None if axes is None else increasing_lattice(
        _lattice_1d(axes[0]), _lattice_1d(axes[1]))
    return separable or lattice_search(corner_lattice(points))


def _cells(grid: 'ZoomGrid', index: int, points: Tensor):
    """Cell corners and local coordinates of canvas points.

    Returns the four corner positions ``(P, 2)`` each of the cell of
    pixel centres around each point (the border cell for points beyond
    the outermost centres) and the local ``(s, t)``, which fall outside
    ``[0, 1]`` exactly where the map is extended.
    """
    h, w = grid.out_shapes[index]
    g = grid.points(index)
    px = points[:, 0].to(g.dtype) - 0.5
    py = points[:, 1].to(g.dtype) - 0.5
    x0 = px.detach().floor().clamp(0, w - 2).long()
    y0 = py.detach().floor().clamp(0, h - 2).long()
    s, t = px - x0, py - y0
    return (g[y0, x0], g[y0, x0 + 1], g[y0 + 1, x0], g[y0 + 1, x0 + 1],
            s[:, None], t[:, None])


def points_to_source(grid: 'ZoomGrid', index: int, points: Tensor) -> Tensor:
    """``ZoomGrid.points_to_source``: canvas ``(P, 2)`` -> source
    ``(P, 2)``, the bilinear interpolation of the grid (differentiable)."""
    p00, p10, p01, p11, s, t = _cells(grid, index, points)
    return ((1 - s) * (1 - t) * p00 + s * (1 - t) * p10
            + (1 - s) * t * p01 + s * t * p11)


def nearest_corner(grid: 'ZoomGrid', index: int, points: Tensor) -> Tensor:
    """``ZoomGrid.nearest_corner``: source ``(P, 2)`` -> ``(P, 2)`` int64
    canvas pixel corners ``(j, i)`` (paper eq. 17)."""
    w = grid.out_shapes[index][1]
    flat = grid.corner_pyramid(index).nearest(points)
    return torch.stack([flat % (w + 1), flat // (w + 1)], dim=1)


def points_to_zoomed(grid: 'ZoomGrid', index: int, points: Tensor,
                     mode: str) -> Tensor:
    """``ZoomGrid.points_to_zoomed``: source ``(P, 2)`` -> canvas
    ``(P, 2)``, the nearest corner, refined to the exact preimage for
    ``mode='exact'``."""
    if mode not in ('nearest', 'exact'):
        raise ValueError(f"box_transform mode must be 'nearest' or "
                         f"'exact', got {mode!r}")
    corner = grid.nearest_corner(index, points)
    nearest = corner.to(grid.grid.dtype)
    if mode == 'nearest' or points.shape[0] == 0:
        return nearest
    if isinstance(grid.corner_pyramid(index), SeparableLattice):
        return invert_separable(grid, index, points, nearest)
    return invert_bilinear(grid, index, points, corner, nearest)


def invert_separable(grid: 'ZoomGrid', index: int, points: Tensor,
                     fallback: Tensor) -> Tensor:
    """``invert_bilinear`` where column ``j`` maps to ``u = xs[j]`` and
    row ``i`` to ``v = ys[i]`` (a separable, increasing grid): each
    axis is then a piecewise-linear map, inverted by one binary search,
    with the same half-cell extension and fallback at the border.

    Args:
        points: ``(P, 2)`` source points.
        fallback: ``(P, 2)`` canvas points kept where the map does not
            reach a point.

    Returns:
        ``(P, 2)`` canvas points in ``fallback``'s dtype.
    """
    g = grid.points(index).detach()
    q = points.detach().double()
    out, inside = [], torch.ones_like(q[:, 0], dtype=torch.bool)
    tol = 1e-6
    for axis, centres in ((0, g[0, :, 0]), (1, g[:, 0, 1])):
        centres = centres.double().contiguous()
        n, value = centres.shape[0], q[:, axis].contiguous()
        left = (torch.searchsorted(centres, value, right=True) - 1).clamp(
            0, n - 2)
        lo, hi = centres[left], centres[left + 1]
        s = (value - lo) / (hi - lo)
        s_lo = torch.where(left == 0, -0.5, 0.0) - tol
        s_hi = torch.where(left == n - 2, 1.5, 1.0) + tol
        inside &= (s >= s_lo) & (s <= s_hi)
        out.append(left + s + 0.5)
    exact = torch.stack(out, dim=1).to(fallback.dtype)
    return torch.where(inside[:, None], exact, fallback)


def invert_bilinear(grid: 'ZoomGrid', index: int, points: Tensor,
                    corner: Tensor, fallback: Tensor,
                    iters: int = 12) -> Tensor:
    """The sub-pixel preimage of source points under the piecewise-bilinear
    map of image ``index``, by Newton's method in the 3 x 3 cells of pixel
    centres around each point's nearest corner (the extended border cells
    included); the first cell that contains the point wins.

    Args:
        points: ``(P, 2)`` source points.
        corner: ``(P, 2)`` int64 their nearest canvas pixel corners.
        fallback: ``(P, 2)`` canvas points kept where no cell contains a
            point (folds, or points the map does not reach).
        iters: Newton steps.

    Returns:
        ``(P, 2)`` canvas points in ``fallback``'s dtype.
    """
    h, w = grid.out_shapes[index]
    g = grid.points(index).detach().double()
    q = points.detach().double()[:, None, :]            # (P, 1, 2)
    # Corner (j, i) is the middle of the cell of centres (j-1, i-1);
    # try that cell first, then its neighbours.
    shift = torch.tensor([[-1, -1], [-2, -1], [0, -1], [-1, -2], [-1, 0],
                          [-2, -2], [0, -2], [-2, 0], [0, 0]],
                         device=corner.device)
    cell = corner[:, None, :] + shift                   # (P, 9, 2)
    x0 = cell[..., 0].clamp(0, w - 2)
    y0 = cell[..., 1].clamp(0, h - 2)
    p00, p10 = g[y0, x0], g[y0, x0 + 1]
    p01, p11 = g[y0 + 1, x0], g[y0 + 1, x0 + 1]
    b, c, d = p10 - p00, p01 - p00, p11 - p10 - p01 + p00
    st = torch.full(x0.shape + (2,), 0.5, dtype=g.dtype, device=g.device)
    for _ in range(iters):  # Newton on P(s, t) = q
        s, t = st[..., :1], st[..., 1:]
        r = p00 + s * b + t * c + s * t * d - q
        js, jt = b + t * d, c + s * d                   # dP/ds, dP/dt
        det = js[..., 0] * jt[..., 1] - js[..., 1] * jt[..., 0]
        det = torch.where(det.abs() > 1e-12, det, torch.ones_like(det))
        ds = (r[..., 0] * jt[..., 1] - r[..., 1] * jt[..., 0]) / det
        dt = (js[..., 0] * r[..., 1] - js[..., 1] * r[..., 0]) / det
        st = (st - torch.stack([ds, dt], dim=-1)).clamp(-2.0, 3.0)
    s, t = st[..., :1], st[..., 1:]
    residual = (p00 + s * b + t * c + s * t * d - q).norm(dim=-1)
    s, t = s[..., 0], t[..., 0]
    # The border cells extend half a cell outward (the linear extension).
    tol = 1e-6
    s_lo = torch.where(x0 == 0, -0.5, 0.0) - tol
    s_hi = torch.where(x0 == w - 2, 1.5, 1.0) + tol
    t_lo = torch.where(y0 == 0, -0.5, 0.0) - tol
    t_hi = torch.where(y0 == h - 2, 1.5, 1.0) + tol
    inside = ((s >= s_lo) & (s <= s_hi) & (t >= t_lo) & (t <= t_hi)
              & (residual <= 1e-6 * max(grid.src_shapes[index])))
    first = inside.to(torch.uint8).argmax(dim=1, keepdim=True)
    x = (x0 + s).gather(1, first)[:, 0] + 0.5
    y = (y0 + t).gather(1, first)[:, 0] + 0.5
    exact = torch.stack([x, y], dim=1).to(fallback.dtype)
    return torch.where(inside.any(dim=1, keepdim=True), exact, fallback)


def to_zoomed(grid: 'ZoomGrid', boxes: Sequence[Tensor], mode: str,
              min_size: float) -> List[Tensor]:
    """``ZoomGrid.to_zoomed``: each box clipped to its source, its two
    corners mapped by ``points_to_zoomed``, the result clipped to the valid
    canvas and held at ``min_size`` canvas pixels."""
    check_boxes(grid, boxes)
    out = []
    for i, b in enumerate(boxes):
        (hs, ws), (ho, wo) = grid.src_shapes[i], grid.out_shapes[i]
        corners = clip_and_hold(b.to(grid.grid.dtype), hs, ws,
                                0.0).reshape(-1, 2)
        zoomed = grid.points_to_zoomed(i, corners, mode).reshape(-1, 4)
        out.append(clip_and_hold(zoomed, ho, wo, min_size))
    return out


def to_source(grid: 'ZoomGrid', boxes: Sequence[Tensor],
              min_size: float) -> List[Tensor]:
    """``ZoomGrid.to_source``: the two corners of each canvas box mapped by
    ``points_to_source``, clipped to the source and held at ``min_size``
    source pixels."""
    check_boxes(grid, boxes)
    out = []
    for i, b in enumerate(boxes):
        hs, ws = grid.src_shapes[i]
        corners = b.to(grid.grid.dtype).reshape(-1, 2)
        src = grid.points_to_source(i, corners).reshape(-1, 4)
        out.append(clip_and_hold(src, hs, ws, min_size))
    return out
