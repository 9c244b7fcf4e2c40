"""The ways to make a grid: each returns ``ZoomGrid``'s arguments.

A grid is ``(B, H_pad, W_pad, 2)`` source positions ``(u, v)``, in
continuous source pixels, of the canvas pixel centres ``(x + 0.5, y +
0.5)`` (see ``zoom_grid``). Each constructor below gives that grid for one
parametrisation, with the per-image valid shapes (``grid_layout``), and
the uniform resize for its neutral input:

* ``offset_grid``: uniform resize + offsets (paper eq. 5-6);
* ``axis_density_grid``: a separable, fold-free zoom from per-axis
  sampling densities (also returns the axes);
* ``lattice_grid``: source positions on a coarse lattice (the saliency
  attraction of ``saliency.attraction``).
"""
from typing import List, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

from .grid_layout import Shape, Shapes, as_shapes, no_autocast, padded_shape


def offset_grid(offsets: Optional[Tensor], src_shape: Shapes,
                out_shape: Shapes, out_pad_shape: Optional[Shape] = None,
                batch_size: Optional[int] = None
                ) -> Tuple[Tensor, List[Shape], List[Shape]]:
    """The grid of ``ZoomGrid.from_offsets`` (its arguments), with the
    valid source and canvas shapes of each image.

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
    src_shapes = as_shapes(src_shape, batch_size)
    out_shapes = as_shapes(out_shape, len(src_shapes))
    pad_h, pad_w = padded_shape(out_shapes, out_pad_shape)
    device = offsets.device if offsets is not None else torch.device('cpu')
    dtype = torch.float32 if offsets is None else torch.promote_types(
        offsets.dtype, torch.float32)

    with no_autocast(device):
        src = torch.tensor(src_shapes, dtype=dtype, device=device)
        out = torch.tensor(out_shapes, dtype=dtype, device=device)
        scale = src / out  # (B, 2): source pixels per canvas pixel (h, w)
        ys = torch.arange(pad_h, dtype=dtype, device=device) + 0.5
        xs = torch.arange(pad_w, dtype=dtype, device=device) + 0.5
        u = (xs[None, :] * scale[:, 1:2])[:, None, :].expand(-1, pad_h, -1)
        v = (ys[None, :] * scale[:, 0:1])[:, :, None].expand(-1, -1, pad_w)
        grid = torch.stack([u, v], dim=-1)
        if offsets is not None:
            dense = F.interpolate(offsets.to(dtype), size=(pad_h, pad_w),
                                  mode='bilinear', align_corners=False)
            half = (src.flip(1) / 2)[:, :, None, None]  # (B, 2[w,h])
            grid = grid + (dense * half).permute(0, 2, 3, 1)
    return grid, src_shapes, out_shapes


def axis_density_grid(density_x: Tensor, density_y: Tensor,
                      src_shape: Shapes, out_shape: Shapes,
                      out_pad_shape: Optional[Shape] = None
                      ) -> Tuple[Tensor, List[Shape], List[Shape],
                                 Tuple[Tensor, Tensor]]:
    """The grid of ``ZoomGrid.from_axis_densities`` (its arguments), the
    valid shapes, and its axes ``(u, v)``: ``(B, W_pad)`` source ``u`` of
    each canvas column and ``(B, H_pad)`` source ``v`` of each row.

    Raises:
        ValueError: for non-positive or non-finite densities.
    """
    for name, d in (('density_x', density_x), ('density_y', density_y)):
        if d.ndim != 2:
            raise ValueError(f'{name} must be (B, n), got {tuple(d.shape)}')
        if not bool(torch.isfinite(d).all()) or not bool((d > 0).all()):
            raise ValueError(
                f'{name} must be positive and finite: the zoom network '
                'diverged (lower its learning rate or the zoom loss '
                'weight, or bound its output)')
    batch = density_x.shape[0]
    src_shapes = as_shapes(src_shape, batch)
    out_shapes = as_shapes(out_shape, batch)
    pad_h, pad_w = padded_shape(out_shapes, out_pad_shape)
    with no_autocast(density_x.device):
        u = _axis_positions(density_x, [w for _, w in out_shapes],
                            [w for _, w in src_shapes], pad_w)
        v = _axis_positions(density_y, [h for h, _ in out_shapes],
                            [h for h, _ in src_shapes], pad_h)
    grid = torch.stack([u[:, None, :].expand(-1, pad_h, -1),
                        v[:, :, None].expand(-1, -1, pad_w)], dim=-1)
    return grid, src_shapes, out_shapes, (u, v)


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


def lattice_grid(positions: Tensor, src_shape: Shapes, out_shape: Shapes,
                 out_pad_shape: Optional[Shape] = None
                 ) -> Tuple[Tensor, List[Shape], List[Shape]]:
    """The grid of ``ZoomGrid.from_lattice`` (its arguments), with the
    valid shapes: the lattice interpolated bilinearly to the canvas pixel
    centres, held at its edge values beyond the valid canvas.

    Raises:
        ValueError: for a lattice smaller than 2 x 2 or non-finite
            positions.
    """
    if positions.ndim != 4 or positions.shape[-1] != 2 or min(
            positions.shape[1:3]) < 2:
        raise ValueError('positions must be (B, m, n, 2) with m, n >= 2, '
                         f'got {tuple(positions.shape)}')
    if not bool(torch.isfinite(positions).all()):
        raise ValueError('positions contain NaN or Inf: the saliency '
                         'network diverged (lower its learning rate)')
    batch = positions.shape[0]
    src_shapes = as_shapes(src_shape, batch)
    out_shapes = as_shapes(out_shape, batch)
    pad_h, pad_w = padded_shape(out_shapes, out_pad_shape)
    device = positions.device
    dtype = torch.promote_types(positions.dtype, torch.float32)
    with no_autocast(device):
        lattice = positions.to(dtype).permute(0, 3, 1, 2)
        rows = []
        for i, ((h, w), (hs, ws)) in enumerate(zip(out_shapes, src_shapes)):
            # align_corners=True: -1 / +1 are the first / last node,
            # i.e. the canvas edges 0 and w
            xs = (torch.arange(pad_w, dtype=dtype, device=device)
                  + 0.5) * (2.0 / w) - 1.0
            ys = (torch.arange(pad_h, dtype=dtype, device=device)
                  + 0.5) * (2.0 / h) - 1.0
            where = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                                dim=-1)[None]
            dense = F.grid_sample(lattice[i:i + 1], where, mode='bilinear',
                                  padding_mode='border', align_corners=True)[0]
            scale = torch.tensor([ws, hs], dtype=dtype, device=device)
            rows.append(dense.permute(1, 2, 0) * scale)
    return torch.stack(rows), src_shapes, out_shapes
