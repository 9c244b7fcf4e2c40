"""Exact searches over the mapped points of one image's grid.

A ``BoundsPyramid`` keeps, for square blocks of output points at
successively coarser levels, the bounding box of where those points map in
the source and one representative point. Branch-and-bound over it answers

* nearest neighbour: which output point maps closest to a source point
  (exact, ties to the smallest raster index), and
* coverage: which blocks of output points can map into a source rectangle
  (a guaranteed superset, for windows of the magnification),

without a brute-force pass over all ``H x W`` points per query and without
torch_cluster. Pruning is exact: a block's bounding box bounds the distance
from a query to any of its points from below, and a real point seen so far
bounds the nearest distance from above.
"""
from typing import List, Optional, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor

_INF = float('inf')
#: Relative slack of the float32 pruning test. Float32 rounding of the
#: bounds stays below 1e-6 relative, so no block holding the nearest point
#: is ever pruned; the final choice is made in float64.
_SLACK = 1e-5


def _block_reduce(points: Tensor, branch: int, op) -> Tensor:
    """``op`` (``torch.minimum`` or ``torch.maximum``) of ``(H, W, C)``
    values over ``branch x branch`` blocks of the first two dimensions:
    ``(ceil(H / branch), ceil(W / branch), C)``, ragged far-edge blocks
    included."""
    sign = -1.0 if op is torch.minimum else 1.0
    x = (sign * points).permute(2, 0, 1)[None]
    height, width = points.shape[:2]
    # Repeating the far edge up to whole blocks changes no min or max, and
    # lets one pooling call reduce every block.
    x = F.pad(x, (0, -width % branch, 0, -height % branch), mode='replicate')
    return sign * F.max_pool2d(x, branch)[0].permute(1, 2, 0)


class BoundsPyramid:
    """Source-space bounds of blocks of output points.

    Level 0 holds the points themselves; a block at level ``l`` covers
    ``branch**l x branch**l`` points (fewer at the image edge) and keeps, in
    one row of ``nodes[l]``, ``(lo_u, lo_v, hi_u, hi_v, rep_u, rep_v)``: the
    bounding box of their source positions and the position of the point
    at the block's centre, whose distance bounds the nearest one from above.

    Args:
        points: ``(H, W, 2)`` source positions ``(u, v)`` of a lattice of
            output points of one image.
        branch: block side growth per level.
        top_nodes: the coarsest level has at most this many blocks.
    """

    def __init__(self, points: Tensor, branch: int = 4,
                 top_nodes: int = 64) -> None:
        points = points.detach().float()
        height, width = points.shape[:2]
        self.branch = branch
        self.shapes: List[Tuple[int, int]] = [(height, width)]
        # level 0: the points themselves (a view where they are contiguous)
        self.points = points.reshape(-1, 2)
        self.nodes: List[Optional[Tensor]] = [None]
        lo = hi = points
        side = 1
        while self.shapes[-1][0] * self.shapes[-1][1] > top_nodes:
            lo = _block_reduce(lo, branch, torch.minimum)
            hi = _block_reduce(hi, branch, torch.maximum)
            side *= branch
            h_nodes, w_nodes = lo.shape[:2]
            rows = (torch.arange(h_nodes, device=points.device) * side
                    + side // 2).clamp(max=height - 1)
            cols = (torch.arange(w_nodes, device=points.device) * side
                    + side // 2).clamp(max=width - 1)
            rep = points[rows[:, None], cols[None, :]]
            self.shapes.append((h_nodes, w_nodes))
            self.nodes.append(torch.cat([lo, hi, rep], dim=-1).reshape(-1, 6))

    @property
    def top(self) -> int:
        return len(self.shapes) - 1

    def children(self, level: int, nodes: Tensor) -> Tuple[Tensor, Tensor]:
        """The blocks at ``level - 1`` inside blocks at ``level``.

        Args:
            nodes: ``(P,)`` flat node indices at ``level``.

        Returns:
            ``(P, branch**2)`` flat child indices and whether each child
            exists: a ragged edge block has fewer children, and its missing
            ones repeat the last row / column.
        """
        b = self.branch
        h_child, w_child = self.shapes[level - 1]
        w_node = self.shapes[level][1]
        step = torch.arange(b, device=nodes.device)
        rows = (nodes // w_node)[:, None] * b + step
        cols = (nodes % w_node)[:, None] * b + step
        inside = (rows < h_child)[:, :, None] & (cols < w_child)[:, None, :]
        flat = rows.clamp(max=h_child - 1)[:, :, None] * w_child \
            + cols.clamp(max=w_child - 1)[:, None, :]
        return flat.reshape(-1, b * b), inside.reshape(-1, b * b)

    def _top_pairs(self, n: int, device: torch.device
                   ) -> Tuple[Tensor, Tensor]:
        """Every (query, top-level block) pair, as flat lists."""
        n_top = self.shapes[self.top][0] * self.shapes[self.top][1]
        nodes = torch.arange(n_top, device=device).repeat(n)
        owner = torch.arange(n, device=device).repeat_interleave(n_top)
        return nodes, owner

    def nearest(self, queries: Tensor) -> Tensor:
        """Raster index of the output point mapped nearest to each query.

        The nearest is decided by Euclidean distance in source pixels in
        float64; among equally near points the smallest raster index (row,
        then column) wins, as ``argmin`` over the flattened grid would pick.

        Args:
            queries: ``(Q, 2)`` source points ``(u, v)``.

        Returns:
            ``(Q,)`` int64 indices into the ``H * W`` points.
        """
        n = queries.shape[0]
        qu, qv = queries[:, 0].float(), queries[:, 1].float()
        # (query, block) pairs still in play
        nodes, owner = self._top_pairs(n, queries.device)
        best = qu.new_full((n,), _INF)  # distance of a real point seen
        for level in range(self.top, 0, -1):
            a = self.nodes[level].index_select(0, nodes)     # (P, 6)
            u, v = qu.index_select(0, owner), qv.index_select(0, owner)
            du = (a[:, 0] - u).clamp_(min=0) + (u - a[:, 2]).clamp_(min=0)
            dv = (a[:, 1] - v).clamp_(min=0) + (v - a[:, 3]).clamp_(min=0)
            lower = du.mul_(du).add_(dv.mul_(dv))
            rep = (a[:, 4] - u).square_().add_((a[:, 5] - v).square_())
            best = best.scatter_reduce(0, owner, rep, 'amin')
            # A block can hold a point as near as the best one seen only if
            # its lower bound does not exceed that distance: keep those.
            keep = torch.nonzero(
                lower <= best.index_select(0, owner) * (1 + _SLACK))[:, 0]
            owner = owner.index_select(0, keep)
            # a repeated child at a ragged edge changes no minimum
            nodes = self.children(level, nodes.index_select(0, keep))[0]
            owner = owner[:, None].expand_as(nodes).reshape(-1)
            nodes = nodes.reshape(-1)
        p = self.points.index_select(0, nodes).double()
        dist = (p[:, 0] - qu.double().index_select(0, owner)).square_() \
            .add_((p[:, 1] - qv.double().index_select(0, owner)).square_())
        nearest = dist.new_full((n,), _INF).scatter_reduce(0, owner, dist,
                                                            'amin')
        big = torch.iinfo(torch.long).max
        ties = torch.where(dist == nearest.index_select(0, owner), nodes, big)
        return ties.new_full((n,), big).scatter_reduce(0, owner, ties, 'amin')

    def covered(self, rects: Tensor) -> Tuple[Tensor, Tensor]:
        """Every output point that maps inside each rectangle.

        Descends the pyramid keeping the (rectangle, block) pairs whose
        bounds meet the rectangle, so the work grows with the number of
        points found, not with ``N x H x W``.

        Args:
            rects: ``(N, 4)`` open source rectangles ``(u1, v1, u2, v2)``,
                compared in their own dtype.

        Returns:
            ``(owner, point)``: flat lists of the rectangle index and the
            raster index of each point strictly inside it.
        """
        rects = rects.detach()
        nodes, owner = self._top_pairs(rects.shape[0], rects.device)
        for level in range(self.top, -1, -1):
            r = rects.index_select(0, owner)
            if level:
                a = self.nodes[level].index_select(0, nodes)
                lo, hi = a[:, 0:2], a[:, 2:4]
            else:
                lo = hi = self.points.index_select(0, nodes)
            meets = ((lo[:, 0] < r[:, 2]) & (hi[:, 0] > r[:, 0])
                     & (lo[:, 1] < r[:, 3]) & (hi[:, 1] > r[:, 1]))
            keep = torch.nonzero(meets)[:, 0]
            nodes, owner = nodes.index_select(0, keep), owner.index_select(
                0, keep)
            if level:
                children, inside = self.children(level, nodes)
                owner = owner[:, None].expand_as(children)
                # repeated children would count a point twice: drop them
                nodes, owner = children[inside], owner[inside]
        return owner, nodes


class SeparableLattice:
    """The searches of ``BoundsPyramid`` over a separable, axis-monotone
    set of points: point ``(i, j)`` maps to ``(xs[j], ys[i])`` with ``xs``
    and ``ys`` strictly increasing (e.g. a ``from_axis_densities`` grid, or
    the uniform one). Each search is then two 1D binary searches, with no
    structure to build; the answers are the pyramid's (ties to the smallest
    raster index; the strict inside test of ``covered``).

    Args:
        xs: ``(w,)`` source ``u`` of the columns.
        ys: ``(h,)`` source ``v`` of the rows.
    """

    def __init__(self, xs: Tensor, ys: Tensor) -> None:
        self.xs = xs.detach().float().contiguous()
        self.ys = ys.detach().float().contiguous()

    @staticmethod
    def _nearest_1d(values: Tensor, queries: Tensor) -> Tensor:
        right = torch.searchsorted(values, queries).clamp(max=len(values) -
                                                          1)
        left = (right - 1).clamp(min=0)
        v, q = values.double(), queries.double()
        closer_left = (q - v[left]).abs() <= (v[right] - q).abs()
        return torch.where(closer_left, left, right)

    def nearest(self, queries: Tensor) -> Tensor:
        """``(Q, 2)`` source points -> ``(Q,)`` raster indices of the
        nearest points (the distance is separable, so is its argmin)."""
        q = queries.detach().to(self.xs.dtype)
        j = self._nearest_1d(self.xs, q[:, 0].contiguous())
        i = self._nearest_1d(self.ys, q[:, 1].contiguous())
        return i * len(self.xs) + j

    def covered(self, rects: Tensor) -> Tuple[Tensor, Tensor]:
        """``(N, 4)`` open source rectangles -> ``(owner, point)``: the
        rectangle index and raster index of every point strictly inside."""
        r = rects.detach().to(self.xs.dtype)
        x0 = torch.searchsorted(self.xs, r[:, 0].contiguous(), right=True)
        x1 = torch.searchsorted(self.xs, r[:, 2].contiguous())
        y0 = torch.searchsorted(self.ys, r[:, 1].contiguous(), right=True)
        y1 = torch.searchsorted(self.ys, r[:, 3].contiguous())
        cols, rows = (x1 - x0).clamp(min=0), (y1 - y0).clamp(min=0)
        counts = cols * rows
        owner = torch.repeat_interleave(
            torch.arange(len(r), device=r.device), counts)
        start = torch.cumsum(counts, 0) - counts
        k = torch.arange(int(counts.sum()), device=r.device) - start[owner]
        width = cols[owner].clamp(min=1)
        i, j = y0[owner] + k // width, x0[owner] + k % width
        return owner, i * len(self.xs) + j


def increasing_lattice(xs: Tensor, ys: Tensor
                       ) -> Optional[SeparableLattice]:
    """The ``SeparableLattice`` of axes ``xs`` and ``ys`` where both are
    strictly increasing (its searches need it), else None."""
    xs, ys = xs.detach(), ys.detach()
    if bool((xs[1:] > xs[:-1]).all()) and bool((ys[1:] > ys[:-1]).all()):
        return SeparableLattice(xs, ys)
    return None


#: Either search structure: both answer ``nearest`` and ``covered``.
Search = Union[BoundsPyramid, SeparableLattice]


def lattice_search(points: Tensor) -> Search:
    """The search structure for ``(H, W, 2)`` mapped points: a
    ``SeparableLattice`` where the points are exactly separable and
    increasing along both axes, else a ``BoundsPyramid``."""
    p = points.detach()
    xs, ys = p[0, :, 0], p[:, 0, 1]
    separable = None
    if (torch.equal(p[..., 0], xs.expand_as(p[..., 0]))
            and torch.equal(p[..., 1], ys[:, None].expand_as(p[..., 1]))):
        separable = increasing_lattice(xs, ys)
    return separable or BoundsPyramid(points)
