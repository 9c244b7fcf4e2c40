"""ZoomGrid: the map from the zoomed canvas to the source image, both ways.

For each image of a batch the grid ``T`` holds, at every output (canvas)
pixel centre ``(x + 0.5, y + 0.5)``, the continuous source position
``(u, v)`` sampled there (paper eq. 1-2, 5-6). Between pixel centres ``T``
is bilinear, and beyond the outermost centres it is extended linearly (not
clamped), so the canvas border ``x = 0, x = w_out`` maps to the source border
in the uniform case and edge boxes transform exactly.

Box corners lie on pixel boundaries (mmdet's convention), so the lookup
table of the corner-aligned forward transform (paper eq. 15-17) is ``T`` on
the lattice of canvas pixel *corners* ``(j, i), 0 <= j <= w, 0 <= i <= h``:
a box then maps exactly under the identity and integer scales, and each
corner lands within half a canvas pixel of its exact image under a uniform
resize. (A lattice of pixel centres would shift every integer box by half a
pixel even under the identity.)

Forward and backward of every mapping stand side by side:

========================  ===========================  ====================
what                      source -> zoomed             zoomed -> source
========================  ===========================  ====================
pixels                    ``warp`` (resampling)        ``unwarp``
points                    ``points_to_zoomed``         ``points_to_source``
boxes                     ``to_zoomed`` (eq. 15-17)    ``to_source``
========================  ===========================  ====================

plus ``magnification`` (eq. 9), the differentiable zoom ratio of boxes, and
``box_magnification``, the area ratio of their transformed boxes (the
paper's ZR metric).
Grids come from offsets (``from_offsets``, the paper's parametrisation),
from per-axis sampling densities (``from_axis_densities``: separable and
fold-free) or from source positions on a coarse lattice (``from_lattice``:
the saliency attraction of ``saliency.attraction``). ``unzoom_features``
resamples features of the canvas back onto the uniform layout (LZU).

Shapes are ``(h, w)`` pixels. Batches may mix valid sizes inside one padded
tensor: image ``i`` occupies the top-left ``src_shapes[i]`` of the source
tensor and the top-left ``out_shapes[i]`` of the canvas; padding is never
sampled and the canvas padding is left at ``padding_value``.
"""
import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor

from .boxes import box_area, clip_and_hold
from .coords import pixel_to_normalized
from .grid_search import (BoundsPyramid, SeparableLattice,
                          increasing_lattice, lattice_search)

Shape = Tuple[int, int]
Shapes = Union[Shape, Sequence[Shape]]
Search = Union[BoundsPyramid, SeparableLattice]

def _as_shapes(shapes: Shapes, batch_size: Optional[int]) -> List[Shape]:
    if len(shapes) == 2 and all(isinstance(s, (int, float)) or (
            isinstance(s, Tensor) and s.ndim == 0) for s in shapes):
        if batch_size is None:
            raise ValueError('a single (h, w) shape needs the batch size')
        shapes = [shapes] * batch_size
    out = [(int(h), int(w)) for h, w in shapes]
    if batch_size is not None and len(out) != batch_size:
        raise ValueError(f'{len(out)} shapes given for a batch of '
                         f'{batch_size} images')
    return out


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


def _axis_positions(density: Tensor, out_sizes: Sequence[int],
                    src_sizes: Sequence[int], pad: int) -> Tensor:
    """``(B, n)`` cell densities -> ``(B, pad)`` source positions of the
    canvas pixel centres along one axis: each valid pixel spans source
    length proportional to ``1 / density``, the valid pixels spanning the
    valid source; padding pixels continue with the last pixel's span."""
    dtype = torch.promote_types(density.dtype, torch.float32)
    rate = F.interpolate(density.to(dtype)[:, None], size=pad,
                         mode='linear', align_corners=False)[:, 0]
    rows = []
    for i, (n_out, n_src) in enumerate(zip(out_sizes, src_sizes)):
        span = 1.0 / rate[i, :n_out]
        span = span * (n_src / span.sum())
        centres = torch.cumsum(span, 0) - span / 2
        tail = centres[-1] + span[-1] * torch.arange(
            1, pad - n_out + 1, dtype=dtype, device=density.device)
        rows.append(torch.cat([centres, tail]))
    return torch.stack(rows)


def _no_autocast(device: torch.device):
    return torch.autocast(device_type=device.type, enabled=False)


def _grid_sample(inputs: Tensor, where: Tensor, **kwargs) -> Tensor:
    """``F.grid_sample(inputs, where, **kwargs)``, the same values.

    PyTorch's CPU kernel parallelises over the batch only, so one image
    (inference) would run on one thread. It is split into a batch of as
    many parts as there are threads: groups of channels where they divide
    evenly (views of the input and output, the grid expanded), else
    chunks of output rows sampling the same, expanded input. About twice
    as fast on 2 cores.
    """
    n, c = inputs.shape[:2]
    parts, h = torch.get_num_threads(), where.shape[1]
    if inputs.device.type != 'cpu' or n != 1 or parts < 2:
        return F.grid_sample(inputs, where, **kwargs)
    if c % parts == 0:
        out = F.grid_sample(
            inputs.reshape(parts, c // parts, *inputs.shape[2:]),
            where.expand(parts, -1, -1, -1), **kwargs)
        return out.reshape(1, c, *out.shape[2:])
    parts = min(parts, h)
    while parts > 1 and h % parts:
        parts -= 1
    if parts < 2:
        return F.grid_sample(inputs, where, **kwargs)
    out = F.grid_sample(inputs.expand(parts, -1, -1, -1),
                        where.reshape(parts, h // parts, *where.shape[2:]),
                        **kwargs)
    return out.transpose(0, 1).reshape(1, c, h, out.shape[-1])


class ZoomGrid:
    """The output-pixel -> source-position map of a batch of images.

    Args:
        grid: ``(B, H_pad, W_pad, 2)`` source positions ``(u, v)`` in
            continuous source pixels, of each canvas pixel centre; only the
            top-left ``out_shapes[i]`` of image ``i`` is meaningful. Kept in
            at least float32.
        src_shapes: the valid source ``(h, w)`` of each image.
        out_shapes: the valid canvas ``(h, w)`` of each image, each side at
            least 2 pixels.
        axes: for a separable grid, ``(u, v)``: ``(B, W_pad)`` source ``u``
            of each canvas column and ``(B, H_pad)`` source ``v`` of each
            row, ``grid[b, i, j] == (u[b, j], v[b, i])``
            (``from_axis_densities`` gives them). The searches of the box
            transforms and of ``magnification`` are then built from them
            instead of from the whole grid (the same answers). ``None``:
            any grid.
    """

    def __init__(self, grid: Tensor, src_shapes: Shapes,
                 out_shapes: Shapes,
                 axes: Optional[Tuple[Tensor, Tensor]] = None) -> None:
        if grid.ndim != 4 or grid.shape[-1] != 2:
            raise ValueError('grid must be (B, H, W, 2), got '
                             f'{tuple(grid.shape)}')
        if not grid.is_floating_point():
            raise TypeError(f'grid must be floating point, got {grid.dtype}')
        batch = grid.shape[0]
        self.grid = grid.to(torch.promote_types(grid.dtype, torch.float32))
        self.src_shapes = _as_shapes(src_shapes, batch)
        self.out_shapes = _as_shapes(out_shapes, batch)
        for (h, w) in self.out_shapes:
            if h < 2 or w < 2 or h > grid.shape[1] or w > grid.shape[2]:
                raise ValueError(
                    f'output shape {(h, w)} must be at least 2x2 and fit '
                    f'the grid of {tuple(grid.shape[1:3])}')
        for (h, w) in self.src_shapes:
            if h < 1 or w < 1:
                raise ValueError(f'empty source shape {(h, w)}')
        if axes is not None:
            u, v = axes
            if tuple(u.shape) != (batch, grid.shape[2]) or \
                    tuple(v.shape) != (batch, grid.shape[1]):
                raise ValueError(
                    f'axes must be (B, W) and (B, H) for a grid of '
                    f'{tuple(grid.shape)}, got {tuple(u.shape)} and '
                    f'{tuple(v.shape)}')
            axes = (u.to(self.grid.dtype), v.to(self.grid.dtype))
        self.axes = axes
        # Search structures, built on first use (no grad): over the corner
        # lattice for the nearest-neighbour transform, over the pixel
        # centres for the windows of the magnification.
        self._corner_pyramids: List[Optional[Search]] = [None] * batch
        self._centre_pyramids: List[Optional[Search]] = [None] * batch

    # ------------------------------------------------------------------
    # construction
    # ------------------------------------------------------------------
    @classmethod
    def from_offsets(cls, offsets: Optional[Tensor], src_shape: Shapes,
                     out_shape: Shapes,
                     out_pad_shape: Optional[Shape] = None,
                     batch_size: Optional[int] = None) -> 'ZoomGrid':
        """Grid = uniform resize + offsets (paper eq. 5-6).

        Args:
            offsets: ``(B, 2, h, w)`` offsets ``(du, dv)`` of any resolution,
                covering the whole padded canvas ``out_pad_shape``; they are
                upsampled bilinearly (``align_corners=False``). Unit: the
                normalised coordinates of ``grid_sample``, i.e. a fraction of
                *half* the image's valid source width (``du``) or height
                (``dv``): ``du = 1`` moves a sample by ``w_src / 2`` source
                pixels. Zero offsets give the uniform resize. ``None`` means
                zero offsets.
            src_shape: valid source ``(h, w)``, one for all or one per image.
            out_shape: valid canvas ``(h, w)``, one for all or one per image.
            out_pad_shape: ``(H, W)`` of the padded canvas; defaults to the
                largest ``out_shape``.
            batch_size: needed only when ``offsets`` is None and the shapes
                are single tuples.

        Raises:
            ValueError: for non-finite offsets or inconsistent shapes.
        """
        if offsets is not None:
            if offsets.ndim != 4 or offsets.shape[1] != 2:
                raise ValueError('offsets must be (B, 2, h, w), got '
                                 f'{tuple(offsets.shape)}')
            batch_size = offsets.shape[0]
            if not bool(torch.isfinite(offsets).all()):
                raise ValueError(
                    'offsets contain NaN or Inf: the offset network diverged '
                    '(lower the learning rate or the zoom loss weight, or '
                    'enable gradient clipping)')
        src_shapes = _as_shapes(src_shape, batch_size)
        out_shapes = _as_shapes(out_shape, len(src_shapes))
        batch_size = len(src_shapes)
        if out_pad_shape is None:
            out_pad_shape = (max(h for h, _ in out_shapes),
                             max(w for _, w in out_shapes))
        pad_h, pad_w = (int(s) for s in out_pad_shape)
        device = offsets.device if offsets is not None else torch.device(
            'cpu')
        dtype = torch.float32 if offsets is None else torch.promote_types(
            offsets.dtype, torch.float32)

        with _no_autocast(device):
            src = torch.tensor(src_shapes, dtype=dtype, device=device)
            out = torch.tensor(out_shapes, dtype=dtype, device=device)
            scale = src / out  # (B, 2): source pixels per canvas pixel (h, w)
            ys = torch.arange(pad_h, dtype=dtype, device=device) + 0.5
            xs = torch.arange(pad_w, dtype=dtype, device=device) + 0.5
            u = (xs[None, :] * scale[:, 1:2])[:, None, :].expand(
                -1, pad_h, -1)
            v = (ys[None, :] * scale[:, 0:1])[:, :, None].expand(
                -1, -1, pad_w)
            grid = torch.stack([u, v], dim=-1)
            if offsets is not None:
                dense = F.interpolate(offsets.to(dtype), size=(pad_h, pad_w),
                                      mode='bilinear', align_corners=False)
                half = (src.flip(1) / 2)[:, :, None, None]  # (B, 2[w,h])
                grid = grid + (dense * half).permute(0, 2, 3, 1)
        return cls(grid, src_shapes, out_shapes)

    @classmethod
    def from_axis_densities(cls, density_x: Tensor, density_y: Tensor,
                            src_shape: Shapes, out_shape: Shapes,
                            out_pad_shape: Optional[Shape] = None
                            ) -> 'ZoomGrid':
        """A separable, fold-free zoom: canvas column ``x`` samples source
        column ``u(x)`` and canvas row ``y`` source row ``v(y)``.

        Each axis is zoomed by a positive density (sampling rate): a canvas
        pixel spans source length proportional to ``1 / density`` there,
        scaled so the valid canvas spans the valid source exactly. ``u``
        and ``v`` are therefore strictly increasing (no fold), axis-aligned
        boxes stay axis-aligned boxes (no shear), and equal densities give
        the uniform resize.

        Args:
            density_x: ``(B, n)`` positive densities over ``n`` equal cells
                spanning the padded canvas width (interpolated linearly to
                its pixels); larger magnifies those columns.
            density_y: ``(B, m)`` the same over the padded canvas height.
            src_shape: valid source ``(h, w)``, one for all or one per image.
            out_shape: valid canvas ``(h, w)``, one for all or one per image.
            out_pad_shape: ``(H, W)`` of the padded canvas; defaults to the
                largest ``out_shape``.

        Raises:
            ValueError: for non-positive or non-finite densities.
        """
        for name, d in (('density_x', density_x), ('density_y', density_y)):
            if d.ndim != 2:
                raise ValueError(f'{name} must be (B, n), got '
                                 f'{tuple(d.shape)}')
            if not bool(torch.isfinite(d).all()) or not bool((d > 0).all()):
                raise ValueError(
                    f'{name} must be positive and finite: the zoom network '
                    'diverged (lower its learning rate or the zoom loss '
                    'weight, or bound its output)')
        batch = density_x.shape[0]
        src_shapes = _as_shapes(src_shape, batch)
        out_shapes = _as_shapes(out_shape, batch)
        if out_pad_shape is None:
            out_pad_shape = (max(h for h, _ in out_shapes),
                             max(w for _, w in out_shapes))
        pad_h, pad_w = (int(s) for s in out_pad_shape)
        with _no_autocast(density_x.device):
            u = _axis_positions(density_x, [w for _, w in out_shapes],
                                [w for _, w in src_shapes], pad_w)
            v = _axis_positions(density_y, [h for h, _ in out_shapes],
                                [h for h, _ in src_shapes], pad_h)
        grid = torch.stack([u[:, None, :].expand(-1, pad_h, -1),
                            v[:, :, None].expand(-1, -1, pad_w)], dim=-1)
        return cls(grid, src_shapes, out_shapes, axes=(u, v))

    @classmethod
    def from_lattice(cls, positions: Tensor, src_shape: Shapes,
                     out_shape: Shapes,
                     out_pad_shape: Optional[Shape] = None) -> 'ZoomGrid':
        """A grid from source positions on a coarse lattice (the saliency
        generators: ``structures.saliency.attraction``).

        Args:
            positions: ``(B, m, n, 2)`` positions ``(x, y)`` as fractions
                of each valid source (0 and 1 its edges), at the lattice
                nodes spanning each valid canvas edge to edge (node ``c`` at
                ``c / (n - 1)`` of its width); interpolated bilinearly to the
                canvas pixel centres, held at the edge values beyond the
                valid canvas. The lattice itself gives the uniform resize.
            src_shape: valid source ``(h, w)``, one for all or one per image.
            out_shape: valid canvas ``(h, w)``, one for all or one per image.
            out_pad_shape: ``(H, W)`` of the padded canvas; defaults to the
                largest ``out_shape``.
        """
        if positions.ndim != 4 or positions.shape[-1] != 2 or min(
                positions.shape[1:3]) < 2:
            raise ValueError('positions must be (B, m, n, 2) with m, n >= 2, '
                             f'got {tuple(positions.shape)}')
        if not bool(torch.isfinite(positions).all()):
            raise ValueError('positions contain NaN or Inf: the saliency '
                             'network diverged (lower its learning rate)')
        batch = positions.shape[0]
        src_shapes = _as_shapes(src_shape, batch)
        out_shapes = _as_shapes(out_shape, batch)
        if out_pad_shape is None:
            out_pad_shape = (max(h for h, _ in out_shapes),
                             max(w for _, w in out_shapes))
        pad_h, pad_w = (int(s) for s in out_pad_shape)
        device = positions.device
        dtype = torch.promote_types(positions.dtype, torch.float32)
        with _no_autocast(device):
            lattice = positions.to(dtype).permute(0, 3, 1, 2)
            rows = []
            for i, ((h, w), (hs, ws)) in enumerate(zip(out_shapes,
                                                       src_shapes)):
                # align_corners=True: -1 / +1 are the first / last node,
                # i.e. the canvas edges 0 and w
                xs = (torch.arange(pad_w, dtype=dtype, device=device)
                      + 0.5) * (2.0 / w) - 1.0
                ys = (torch.arange(pad_h, dtype=dtype, device=device)
                      + 0.5) * (2.0 / h) - 1.0
                where = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                                    dim=-1)[None]
                dense = F.grid_sample(lattice[i:i + 1], where,
                                      mode='bilinear', padding_mode='border',
                                      align_corners=True)[0]
                scale = torch.tensor([ws, hs], dtype=dtype, device=device)
                rows.append(dense.permute(1, 2, 0) * scale)
        return cls(torch.stack(rows), src_shapes, out_shapes)

    @classmethod
    def uniform(cls, src_shape: Shapes, out_shape: Shapes,
                out_pad_shape: Optional[Shape] = None,
                batch_size: Optional[int] = None,
                device: Optional[torch.device] = None) -> 'ZoomGrid':
        """The plain resize of each source onto its canvas."""
        grid = cls.from_offsets(None, src_shape, out_shape, out_pad_shape,
                                batch_size)
        if device is not None:
            grid = grid.to(device)
        return grid

    def to(self, device: Union[str, torch.device]) -> 'ZoomGrid':
        axes = None if self.axes is None else tuple(a.to(device)
                                                    for a in self.axes)
        return ZoomGrid(self.grid.to(device), self.src_shapes,
                        self.out_shapes, axes)

    def detach(self) -> 'ZoomGrid':
        """The same map, cut from the graph of whatever made it."""
        axes = None if self.axes is None else tuple(a.detach()
                                                    for a in self.axes)
        return ZoomGrid(self.grid.detach(), self.src_shapes, self.out_shapes,
                        axes)

    def __deepcopy__(self, memo: dict) -> 'ZoomGrid':
        # A ZoomGrid is never modified, so copies may share it: mmdet deep-
        # copies data samples (e.g. for the RPN), and each would otherwise
        # duplicate a full-resolution grid.
        return self

    def __len__(self) -> int:
        return self.grid.shape[0]

    def __getitem__(self, index: int) -> 'ZoomGrid':
        """The one-image grid of ``index``, cropped to its valid canvas."""
        h, w = self.out_shapes[index]
        axes = None if self.axes is None else (
            self.axes[0][index:index + 1, :w],
            self.axes[1][index:index + 1, :h])
        return ZoomGrid(self.grid[index:index + 1, :h, :w],
                        [self.src_shapes[index]], [self.out_shapes[index]],
                        axes)

    @property
    def out_pad_shape(self) -> Shape:
        return tuple(self.grid.shape[1:3])

    def uniform_scale(self, index: int) -> Tuple[float, float]:
        """Source pixels per canvas pixel ``(x, y)`` of the plain resize."""
        (hs, ws), (ho, wo) = self.src_shapes[index], self.out_shapes[index]
        return ws / wo, hs / ho

    def points(self, index: int) -> Tensor:
        """``(h, w, 2)`` source positions of image ``index``'s valid canvas
        pixel centres (a view of the grid, differentiable)."""
        h, w = self.out_shapes[index]
        return self.grid[index, :h, :w]

    def corners(self, index: int) -> Tensor:
        """``(h + 1, w + 1, 2)`` source positions of image ``index``'s
        canvas pixel corners ``(j, i)``: the piecewise-bilinear map at the
        lattice of pixel boundaries, extended linearly at the border (the
        lookup table of the forward box transform; not differentiable)."""
        g = self.points(index).detach()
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

    def corner_pyramid(self, index: int) -> Search:
        """Nearest-neighbour search over the corner lattice (cached)."""
        if self._corner_pyramids[index] is None:
            # a separable grid's corners are separable: the lattice of each
            # axis's centres (the values ``corners`` gives, exactly)
            self._corner_pyramids[index] = self._separable_search(
                index, _lattice_1d) or lattice_search(self.corners(index))
        return self._corner_pyramids[index]

    def centre_pyramid(self, index: int) -> Search:
        """Block bounds of the mapped pixel centres (cached)."""
        if self._centre_pyramids[index] is None:
            self._centre_pyramids[index] = self._separable_search(
                index, lambda centres: centres) or lattice_search(
                    self.points(index))
        return self._centre_pyramids[index]

    def _separable_search(self, index: int, lattice: Callable[[Tensor],
                                                              Tensor]
                          ) -> Optional[SeparableLattice]:
        """The search over ``lattice`` of image ``index``'s axes where they
        are given and increasing, else None."""
        if self.axes is None:
            return None
        h, w = self.out_shapes[index]
        return increasing_lattice(lattice(self.axes[0][index, :w].detach()),
                                  lattice(self.axes[1][index, :h].detach()))

    # ------------------------------------------------------------------
    # pixels: source -> zoomed
    # ------------------------------------------------------------------
    def warp(self, images: Tensor, padding_value: float = 0.0,
             mode: str = 'bilinear') -> Tensor:
        """Resampling of source images onto the canvas.

        Args:
            images: ``(B, C, H_src_pad, W_src_pad)``; image ``i`` valid in
                its top-left ``src_shapes[i]``.
            padding_value: written to the canvas outside each valid region.
            mode: ``'bilinear'`` (images) or ``'nearest'`` (label maps and
                masks: each canvas pixel takes the source pixel its centre
                falls in, so labels are never blended).

        Returns:
            ``(B, C, H_pad, W_pad)`` in ``promote(images.dtype, float32)``.
            Samples beyond the outermost source pixel centres take the edge
            pixel (as ``F.interpolate`` does), never padding.
        """
        if mode not in ('bilinear', 'nearest'):
            raise ValueError(f"warp mode must be 'bilinear' or 'nearest', "
                             f'got {mode!r}')
        if images.ndim != 4 or images.shape[0] != len(self):
            raise ValueError(f'images must be ({len(self)}, C, H, W), got '
                             f'{tuple(images.shape)}')
        pad_h, pad_w = images.shape[-2:]
        for (h, w) in self.src_shapes:
            if h > pad_h or w > pad_w:
                raise ValueError(f'source shape {(h, w)} exceeds the image '
                                 f'tensor {(pad_h, pad_w)}')
        dtype = torch.promote_types(images.dtype, self.grid.dtype)
        with _no_autocast(images.device):
            grid = self.grid.to(dtype)
            # grid_sample's border mode clamps to the outermost pixel
            # centres of the whole tensor: an image smaller than its padded
            # tensor is clamped to its own first
            if any(s != (pad_h, pad_w) for s in self.src_shapes):
                src = torch.tensor(self.src_shapes, dtype=dtype,
                                   device=grid.device)
                hi = (src.flip(1) - 0.5)[:, None, None, :]
                grid = torch.maximum(torch.minimum(grid, hi),
                                     grid.new_tensor(0.5))
            norm = pixel_to_normalized(grid, grid.new_tensor([pad_w, pad_h]))
            out = _grid_sample(images.to(dtype), norm, mode=mode,
                                padding_mode='border', align_corners=False)
        for i, (h, w) in enumerate(self.out_shapes):
            out[i, :, h:, :] = padding_value
            out[i, :, :, w:] = padding_value
        return out

    def unwarp(self, index: int, canvas: Tensor, mode: str = 'bilinear',
               size: Optional[Shape] = None, step: int = 4) -> Tensor:
        """Resampling of canvas images back onto image ``index``'s source
        (the inverse of ``warp``: predicted masks and segmentation maps).

        Each output pixel centre takes the canvas value at its preimage
        under the grid: ``points_to_zoomed(mode='exact')`` on a lattice of
        every ``step``-th output pixel centre (both outermost centres
        included), interpolated bilinearly in between. Source points the
        canvas does not show take the nearest canvas pixel.

        Args:
            index: the image of the batch.
            canvas: ``(N, C, h, w)``: ``N`` maps on image ``index``'s valid
                canvas ``out_shapes[index]`` (``h, w``).
            mode: ``'bilinear'`` (probabilities) or ``'nearest'`` (labels).
            size: ``(H, W)`` of the output: the source resized uniformly to
                it (e.g. the original image); ``None``: the source.
            step: the spacing of the exactly inverted lattice, in output
                pixels (1: every pixel).

        Returns:
            ``(N, C, H, W)`` in ``promote(canvas.dtype, float32)``.
        """
        if mode not in ('bilinear', 'nearest'):
            raise ValueError(f"unwarp mode must be 'bilinear' or 'nearest', "
                             f'got {mode!r}')
        (hs, ws), (ho, wo) = self.src_shapes[index], self.out_shapes[index]
        if canvas.ndim != 4 or tuple(canvas.shape[-2:]) != (ho, wo):
            raise ValueError(f'canvas must be (N, C, {ho}, {wo}), got '
                             f'{tuple(canvas.shape)}')
        H, W = (hs, ws) if size is None else (int(size[0]), int(size[1]))
        dtype = torch.promote_types(canvas.dtype, self.grid.dtype)
        device = self.grid.device
        ny, nx = (max(2, math.ceil((n - 1) / step) + 1) for n in (H, W))
        ys = torch.linspace(0.5, H - 0.5, ny, dtype=dtype, device=device)
        xs = torch.linspace(0.5, W - 0.5, nx, dtype=dtype, device=device)
        lattice = torch.stack(torch.meshgrid(xs * (ws / W), ys * (hs / H),
                                             indexing='xy'),
                              dim=-1).reshape(-1, 2)
        with torch.no_grad(), _no_autocast(device):
            zoomed = self.points_to_zoomed(index, lattice, mode='exact')
            zoomed = zoomed.to(dtype).reshape(1, ny, nx, 2).permute(
                0, 3, 1, 2)
            # the lattice's outer points are the outermost pixel centres
            dense = F.interpolate(zoomed, size=(H, W), mode='bilinear',
                                  align_corners=True)[0].permute(1, 2, 0)
            norm = torch.stack([pixel_to_normalized(dense[..., 0], wo),
                                pixel_to_normalized(dense[..., 1], ho)],
                               dim=-1)
            return F.grid_sample(
                canvas.to(device=device, dtype=dtype),
                norm[None].expand(canvas.shape[0], -1, -1, -1), mode=mode,
                padding_mode='border', align_corners=False)

    def zoom_features(self, features: Tensor, stride: float) -> Tensor:
        """Resample feature maps computed on the *uniform* resize onto the
        zoomed canvas (ZoomDet-rb's zoom), at one pyramid level: what the
        features of ``warp``'s canvas would be if features commuted with
        the warp. ``unzoom_features`` goes the other way.

        Cell ``(r, c)`` of image ``i`` has its centre at canvas point
        ``p = ((c + 0.5) s, (r + 0.5) s)``; it takes the feature at the
        uniform canvas position of the source point the grid sends ``p`` to,
        ``grid(p) * canvas_i / source_i``, bilinearly (``grid(p)``: the
        bilinear interpolation of the grid between pixel centres). A
        uniform grid gives the features back (to float rounding).

        Args:
            features: ``(B, C, H_f, W_f)`` features of the padded uniform
                canvas batch, cell ``(r, c)`` covering canvas pixels
                ``[c s, (c + 1) s)``; image ``i`` shows its source resized
                uniformly to ``out_shapes[i]``.
            stride: ``s``, canvas pixels per feature cell.

        Returns:
            ``(B, C, H_f, W_f)`` in the features' dtype, differentiable in
            the features and in the grid (the detection loss reaches the
            zoom through the sampling positions).
        """
        if features.ndim != 4 or features.shape[0] != len(self):
            raise ValueError(f'features must be ({len(self)}, C, H, W), got '
                             f'{tuple(features.shape)}')
        hf, wf = features.shape[-2:]
        pad_h, pad_w = self.out_pad_shape
        dtype, device = self.grid.dtype, self.grid.device
        with _no_autocast(device):
            xs = (torch.arange(wf, dtype=dtype, device=device) + 0.5) * stride
            ys = (torch.arange(hf, dtype=dtype, device=device) + 0.5) * stride
            centres = torch.stack(
                [pixel_to_normalized(xs, pad_w)[None, :].expand(hf, -1),
                 pixel_to_normalized(ys, pad_h)[:, None].expand(-1, wf)],
                dim=-1)[None].expand(len(self), -1, -1, -1)
            source = F.grid_sample(self.grid.permute(0, 3, 1, 2), centres,
                                   mode='bilinear', padding_mode='border',
                                   align_corners=False)
            # source pixels -> uniform canvas pixels, per image and axis
            per_pixel = torch.tensor([self.uniform_scale(i)
                                      for i in range(len(self))],
                                     dtype=dtype, device=device)
            uniform = source / per_pixel[:, :, None, None]
            where = torch.stack(
                [pixel_to_normalized(uniform[:, 0], stride * wf),
                 pixel_to_normalized(uniform[:, 1], stride * hf)], dim=-1)
        return _grid_sample(features, where.to(features.dtype),
                            mode='bilinear', padding_mode='border',
                            align_corners=False)

    def unzoom_features(self, features: Tensor, stride: float,
                        step: float = 8.0) -> Tensor:
        """Resample feature maps computed on the zoomed canvas back onto the
        uniform layout (LZU's unzoom), at one pyramid level.

        Cell ``(r, c)`` of image ``i`` has its centre at canvas pixel
        ``((c + 0.5) s, (r + 0.5) s)`` of the *uniform* resize, which shows
        the source point ``p`` there; it takes the feature at the zoomed
        canvas position of ``p``, bilinearly. That position is the exact
        inverse (``points_to_zoomed(mode='exact')``) on a lattice of every
        ``step``-th canvas pixel, computed once per grid for all levels, and
        bilinear in between: a uniform grid gives the features back (to
        float rounding).

        Args:
            features: ``(B, C, H_f, W_f)`` features of the padded canvas
                batch, cell ``(r, c)`` covering canvas pixels
                ``[c s, (c + 1) s)``.
            stride: ``s``, canvas pixels per feature cell.
            step: the spacing of the exactly inverted lattice, canvas
                pixels.

        Returns:
            ``(B, C, H_f, W_f)`` in the features' dtype; the sampling
            positions carry no gradient, the features do.
        """
        if features.ndim != 4 or features.shape[0] != len(self):
            raise ValueError(f'features must be ({len(self)}, C, H, W), got '
                             f'{tuple(features.shape)}')
        hf, wf = features.shape[-2:]
        lattice = self._uniform_inverse(step, (hf * stride, wf * stride))
        ny, nx = lattice.shape[-2:]
        dtype = lattice.dtype
        with torch.no_grad(), _no_autocast(lattice.device):
            xs = (torch.arange(wf, dtype=dtype, device=lattice.device)
                  + 0.5) * (stride * 2.0 / (step * (nx - 1))) - 1.0
            ys = (torch.arange(hf, dtype=dtype, device=lattice.device)
                  + 0.5) * (stride * 2.0 / (step * (ny - 1))) - 1.0
            cells = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                                dim=-1)[None].expand(len(self), -1, -1, -1)
            zoomed = F.grid_sample(lattice, cells, mode='bilinear',
                                   align_corners=True)
            where = torch.stack(
                [pixel_to_normalized(zoomed[:, 0], stride * wf),
                 pixel_to_normalized(zoomed[:, 1], stride * hf)], dim=-1)
        return _grid_sample(features, where.to(features), mode='bilinear',
                            padding_mode='border', align_corners=False)

    def _uniform_inverse(self, step: float, extent: Tuple[float, float]
                         ) -> Tensor:
        """``(B, 2, n_y, n_x)`` zoomed canvas positions of the source points
        that the uniform resize shows at canvas points ``(k step, l step)``,
        the lattice covering ``extent`` (canvas pixels); cached per step and
        extent."""
        key = (float(step), int(math.ceil(extent[0] / step)),
               int(math.ceil(extent[1] / step)))
        cache = self.__dict__.setdefault('_inverse_cache', {})
        if key not in cache:
            ny, nx = key[1] + 1, key[2] + 1
            dtype, device = self.grid.dtype, self.grid.device
            with torch.no_grad(), _no_autocast(device):
                xs = torch.arange(nx, dtype=dtype, device=device) * step
                ys = torch.arange(ny, dtype=dtype, device=device) * step
                points = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                                     dim=-1).reshape(-1, 2)
                out = []
                for i in range(len(self)):
                    source = points * points.new_tensor(self.uniform_scale(i))
                    zoomed = self.points_to_zoomed(i, source, mode='exact')
                    out.append(zoomed.reshape(ny, nx, 2).permute(2, 0, 1))
            cache[key] = torch.stack(out)
        return cache[key]

    # ------------------------------------------------------------------
    # points: zoomed -> source (bilinear, extended) and its inverse
    # ------------------------------------------------------------------
    def _cells(self, index: int, points: Tensor):
        """Cell corners and local coordinates of canvas points.

        Returns the four corner positions ``(P, 2)`` each of the cell of
        pixel centres around each point (the border cell for points beyond
        the outermost centres) and the local ``(s, t)``, which fall outside
        ``[0, 1]`` exactly where the map is extended.
        """
        h, w = self.out_shapes[index]
        g = self.points(index)
        px = points[:, 0].to(g.dtype) - 0.5
        py = points[:, 1].to(g.dtype) - 0.5
        x0 = px.detach().floor().clamp(0, w - 2).long()
        y0 = py.detach().floor().clamp(0, h - 2).long()
        s, t = px - x0, py - y0
        return (g[y0, x0], g[y0, x0 + 1], g[y0 + 1, x0], g[y0 + 1, x0 + 1],
                s[:, None], t[:, None])

    def points_to_source(self, index: int, points: Tensor) -> Tensor:
        """Canvas points ``(P, 2)`` -> source points ``(P, 2)``: bilinear
        interpolation of the grid, linearly extended past the border."""
        p00, p10, p01, p11, s, t = self._cells(index, points)
        return ((1 - s) * (1 - t) * p00 + s * (1 - t) * p10
                + (1 - s) * t * p01 + s * t * p11)

    def nearest_corner(self, index: int, points: Tensor) -> Tensor:
        """``(P, 2)`` source points -> ``(P, 2)`` int64 canvas pixel corners
        ``(j, i)`` whose mapped position is nearest (paper eq. 17); ties go
        to the smallest raster index (row ``i``, then column ``j``)."""
        w = self.out_shapes[index][1]
        flat = self.corner_pyramid(index).nearest(points)
        return torch.stack([flat % (w + 1), flat // (w + 1)], dim=1)

    def points_to_zoomed(self, index: int, points: Tensor,
                         mode: str = 'nearest') -> Tensor:
        """Source points ``(P, 2)`` -> canvas points ``(P, 2)``.

        ``'nearest'``: the canvas pixel corner whose mapped position is
        nearest. ``'exact'``: the sub-pixel preimage under the
        piecewise-bilinear map, searched in the 3 x 3 cells of pixel centres
        around that corner (the extended border cells included); where no
        cell contains the point (folds, or points the map does not reach)
        the nearest corner is kept.
        """
        if mode not in ('nearest', 'exact'):
            raise ValueError(f"box_transform mode must be 'nearest' or "
                             f"'exact', got {mode!r}")
        corner = self.nearest_corner(index, points)
        nearest = corner.to(self.grid.dtype)
        if mode == 'nearest' or points.shape[0] == 0:
            return nearest
        if isinstance(self.corner_pyramid(index), SeparableLattice):
            return self._invert_separable(index, points, nearest)
        return self._invert_bilinear(index, points, corner, nearest)

    def _invert_separable(self, index: int, points: Tensor,
                          fallback: Tensor) -> Tensor:
        """``_invert_bilinear`` where column ``j`` maps to ``u = xs[j]`` and
        row ``i`` to ``v = ys[i]`` (a separable, increasing grid): each
        axis is then a piecewise-linear map, inverted by one binary search,
        with the same half-cell extension and fallback at the border."""
        g = self.points(index).detach()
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

    def _invert_bilinear(self, index: int, points: Tensor, corner: Tensor,
                         fallback: Tensor, iters: int = 12) -> Tensor:
        h, w = self.out_shapes[index]
        g = self.points(index).detach().double()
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
        st = torch.full(x0.shape + (2,), 0.5, dtype=g.dtype,
                        device=g.device)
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
                  & (residual <= 1e-6 * max(self.src_shapes[index])))
        first = inside.to(torch.uint8).argmax(dim=1, keepdim=True)
        x = (x0 + s).gather(1, first)[:, 0] + 0.5
        y = (y0 + t).gather(1, first)[:, 0] + 0.5
        exact = torch.stack([x, y], dim=1).to(fallback.dtype)
        return torch.where(inside.any(dim=1, keepdim=True), exact, fallback)

    # ------------------------------------------------------------------
    # boxes: source -> zoomed and zoomed -> source
    # ------------------------------------------------------------------
    def to_zoomed(self, boxes: Sequence[Tensor], mode: str = 'nearest',
                  min_size: float = 1.0) -> List[Tensor]:
        """Corner-aligned transform of source boxes to the canvas (GT).

        Each box is clipped to its source image, its two corners are mapped
        by ``points_to_zoomed`` (``mode``), and the result is clipped to the
        valid canvas and held at ``min_size`` canvas pixels; no box is
        dropped.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy source boxes.
            mode: ``'nearest'`` (paper) or ``'exact'``.
            min_size: smallest width/height kept, in canvas pixels.

        Returns:
            per image, ``(N_i, 4)`` xyxy canvas boxes (grid dtype).
        """
        self._check_boxes(boxes)
        out = []
        for i, b in enumerate(boxes):
            (hs, ws), (ho, wo) = self.src_shapes[i], self.out_shapes[i]
            corners = clip_and_hold(b.to(self.grid.dtype), hs, ws,
                                    0.0).reshape(-1, 2)
            zoomed = self.points_to_zoomed(i, corners, mode).reshape(-1, 4)
            out.append(clip_and_hold(zoomed, ho, wo, min_size))
        return out

    def to_source(self, boxes: Sequence[Tensor],
                  min_size: float = 0.0) -> List[Tensor]:
        """Backward transform of canvas boxes (predictions) to the source.

        Bilinear interpolation of the grid at the two corners (paper: "the
        nearest neighbor search is saved"), then clipping to the source
        image; a box is held at ``min_size`` source pixels.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy canvas boxes.
            min_size: smallest width/height kept, in source pixels.

        Returns:
            per image, ``(N_i, 4)`` xyxy source boxes (grid dtype).
        """
        self._check_boxes(boxes)
        out = []
        for i, b in enumerate(boxes):
            hs, ws = self.src_shapes[i]
            corners = b.to(self.grid.dtype).reshape(-1, 2)
            src = self.points_to_source(i, corners).reshape(-1, 4)
            out.append(clip_and_hold(src, hs, ws, min_size))
        return out

    def _check_boxes(self, boxes: Sequence[Tensor]) -> None:
        if len(boxes) != len(self):
            raise ValueError(f'{len(boxes)} box tensors given for a batch of '
                             f'{len(self)} images')
        for b in boxes:
            if b.ndim != 2 or b.shape[1] != 4:
                raise ValueError(f'boxes must be (N, 4), got {tuple(b.shape)}')

    def pixel_magnification(self, index: int) -> Tensor:
        """``(h, w)`` local area magnification at each canvas pixel of image
        ``index``, relative to the uniform resize (1.0 there): the uniform
        source area of a canvas pixel over the area it maps from,
        ``k_x k_y / |det dT/dx|`` (central differences of the grid)."""
        g = self.points(index).detach()
        du_dy, du_dx = torch.gradient(g[..., 0])
        dv_dy, dv_dx = torch.gradient(g[..., 1])
        det = (du_dx * dv_dy - du_dy * dv_dx).abs()
        kx, ky = self.uniform_scale(index)
        return (kx * ky) / det.clamp(min=1e-12)

    # ------------------------------------------------------------------
    # zoom ratio (paper eq. 9)
    # ------------------------------------------------------------------
    def magnification(self, boxes: Sequence[Tensor],
                      min_size: float = 1.0) -> List[Tensor]:
        """Differentiable zoom ratio of source boxes (paper eq. 9).

        ``m_i = sum(a_i') / sum(a_i)`` relative to the uniform resize: the
        box mask ``a_i`` is sampled at every canvas pixel's source position
        (``a_i'(x) = a_i(T(x))``), summed, and divided by the box area in
        canvas pixels under the plain resize. ``a_i`` is the box mask
        bilinearly interpolated at the canvas resolution: the fraction of a
        uniform canvas pixel's footprint (``k_x x k_y`` source pixels)
        centred at ``(u, v)`` that lies in the box. This is exactly the
        bilinear sampling of the binary mask on a lattice of spacing ``k``
        aligned to the box edges, so the gradient w.r.t. the grid (hence the
        offsets) is that of eq. 11-14, nonzero in a ``k``-wide band around
        the box edges, and a uniform grid gives ``m_i = 1`` exactly (for
        ``k = 1`` and integer boxes it *is* ``grid_sample`` of the pixel
        mask).

        Only canvas pixels that can map into the box are visited (windows
        from the search pyramid), so time and memory grow with the boxes'
        zoomed areas, not with ``N x H x W``.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy source boxes (clipped to the
                image; held at ``min_size`` source pixels).

        Returns:
            per image, ``(N_i,)`` zoom ratios, differentiable w.r.t. the
            grid; 1.0 for the uniform resize.
        """
        self._check_boxes(boxes)
        return [self._magnification(i, b, min_size)
                for i, b in enumerate(boxes)]

    def box_magnification(self, boxes: Sequence[Tensor],
                          mode: str = 'exact') -> List[Tensor]:
        """The paper's ZR of source boxes: the area of each transformed box
        (``to_zoomed``, ``mode``) over its area under the plain resize, so
        the uniform resize gives 1.0 (not differentiable).

        Unlike ``magnification`` (the share of canvas pixels that sample
        the box), this reads only the two corners, so it is blind to what
        the zoom does inside a box, and counts the whole box even when the
        canvas does not show part of it.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy source boxes (clipped to the
                image, held at one source pixel).
            mode: the forward transform, ``'exact'`` or ``'nearest'``.

        Returns:
            per image, ``(N_i,)`` area ratios.
        """
        self._check_boxes(boxes)
        held = [clip_and_hold(b.detach().to(self.grid.dtype), h, w, 1.0)
                for b, (h, w) in zip(boxes, self.src_shapes)]
        zoomed = self.to_zoomed(held, mode=mode, min_size=0.0)
        return [box_area(z) * math.prod(self.uniform_scale(i)) / box_area(b)
                for i, (b, z) in enumerate(zip(held, zoomed))]

    def _magnification(self, index: int, boxes: Tensor,
                       min_size: float) -> Tensor:
        (hs, ws), _ = self.src_shapes[index], self.out_shapes[index]
        kx, ky = self.uniform_scale(index)
        boxes = clip_and_hold(boxes.to(self.grid.dtype), hs, ws, min_size)
        n = boxes.shape[0]
        support = boxes + boxes.new_tensor([-kx, -ky, kx, ky]) / 2
        owner, pixel = self.centre_pyramid(index).covered(support)
        w = self.out_shapes[index][1]
        flat = pixel // w * self.grid.shape[2] + pixel % w
        # gathered from the batch grid itself: one gradient buffer
        uv = self.grid[index].reshape(-1, 2).index_select(0, flat)
        b = boxes.index_select(0, owner)
        cover_x = (torch.minimum(uv[:, 0] + kx / 2, b[:, 2])
                   - torch.maximum(uv[:, 0] - kx / 2, b[:, 0])).clamp(min=0)
        cover_y = (torch.minimum(uv[:, 1] + ky / 2, b[:, 3])
                   - torch.maximum(uv[:, 1] - ky / 2, b[:, 1])).clamp(min=0)
        zoomed_area = cover_x.new_zeros(n).index_add(0, owner,
                                                     cover_x * cover_y)
        # Each canvas pixel adds the part of its uniform footprint inside
        # the box, so both sums are in source pixels^2 and uniform gives 1.
        return zoomed_area / box_area(boxes)


def original_box_ratios(grid: ZoomGrid, boxes: Tensor,
                        scale_factor: Tuple[float, float]
                        ) -> Dict[str, Tensor]:
    """Both zoom ratios of one image's boxes given in original-image pixels
    (the source is the original resized by ``scale_factor = (sx, sy)``):
    ``mask`` (``magnification``, eq. 9) and ``box``
    (``box_magnification``, the paper's ZR), ``(N,)`` each, on the CPU,
    without gradient."""
    sx, sy = scale_factor
    source = boxes.to(grid.grid.device, torch.float32) * torch.tensor(
        [sx, sy, sx, sy], device=grid.grid.device)
    with torch.no_grad():
        return dict(mask=grid.magnification([source])[0].cpu(),
                    box=grid.box_magnification([source])[0].cpu())
