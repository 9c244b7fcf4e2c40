"""Resampling through a grid: images and features, both ways.

``warp`` samples source images at the grid (source -> zoomed); ``unwarp``
samples canvas maps at the grid's exact inverse (zoomed -> source). The
feature versions do the same at one pyramid level of stride ``s``:
``zoom_features`` takes features of the uniform canvas onto the zoomed one
(ZoomDet-rb), ``unzoom_features`` features of the zoomed canvas back onto
the uniform one (LZU). All sample with ``F.grid_sample(...,
align_corners=False)``, through ``threaded_grid_sample`` where one CPU
image would otherwise run on one thread.
"""
import math
from typing import TYPE_CHECKING, Optional

import torch
import torch.nn.functional as F
from torch import Tensor

from .coords import pixel_to_normalized
from .grid_layout import Shape, no_autocast

if TYPE_CHECKING:
    from .zoom_grid import ZoomGrid


def threaded_grid_sample(inputs: Tensor, where: Tensor, **kwargs) -> Tensor:
    """``F.grid_sample(inputs, where, **kwargs)``, the same values.

    PyTorch's CPU kernel parallelises over the batch only, so one image
    (inference) would run on one thread. It is split into a batch of as
    many parts as there are threads: groups of channels where they divide
    evenly (views of the input and output, the grid expanded), else
    chunks of output rows sampling the same, expanded input.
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


def warp(grid: 'ZoomGrid', images: Tensor, padding_value: float,
         mode: str) -> Tensor:
    """``ZoomGrid.warp``: ``(B, C, H_src_pad, W_src_pad)`` source images
    -> ``(B, C, H_pad, W_pad)`` canvas.

    Each image's samples are clamped to its own outermost pixel centres
    (``grid_sample``'s border mode alone would clamp to the padded
    tensor's), so padding is never sampled.
    """
    if mode not in ('bilinear', 'nearest'):
        raise ValueError(f"warp mode must be 'bilinear' or 'nearest', "
                         f'got {mode!r}')
    if images.ndim != 4 or images.shape[0] != len(grid):
        raise ValueError(f'images must be ({len(grid)}, C, H, W), got '
                         f'{tuple(images.shape)}')
    pad_h, pad_w = images.shape[-2:]
    for (h, w) in grid.src_shapes:
        if h > pad_h or w > pad_w:
            raise ValueError(f'source shape {(h, w)} exceeds the image '
                             f'tensor {(pad_h, pad_w)}')
    dtype = torch.promote_types(images.dtype, grid.grid.dtype)
    with no_autocast(images.device):
        positions = grid.grid.to(dtype)
        # grid_sample's border mode clamps to the outermost pixel
        # centres of the whole tensor: an image smaller than its padded
        # tensor is clamped to its own first
        if any(s != (pad_h, pad_w) for s in grid.src_shapes):
            src = torch.tensor(grid.src_shapes, dtype=dtype,
                               device=positions.device)
            hi = (src.flip(1) - 0.5)[:, None, None, :]
            positions = torch.maximum(torch.minimum(positions, hi),
                                      positions.new_tensor(0.5))
        norm = pixel_to_normalized(positions,
                                   positions.new_tensor([pad_w, pad_h]))
        out = threaded_grid_sample(images.to(dtype), norm, mode=mode,
                                   padding_mode='border',
                                   align_corners=False)
    for i, (h, w) in enumerate(grid.out_shapes):
        out[i, :, h:, :] = padding_value
        out[i, :, :, w:] = padding_value
    return out


def unwarp(grid: 'ZoomGrid', index: int, canvas: Tensor, mode: str,
           size: Optional[Shape], step: int) -> Tensor:
    """``ZoomGrid.unwarp``: ``(N, C, h, w)`` maps on image ``index``'s
    valid canvas -> ``(N, C, H, W)`` on its source (or ``size``).

    Each output pixel centre takes the canvas value at its preimage under
    the grid: ``points_to_zoomed(mode='exact')`` on a lattice of every
    ``step``-th output pixel centre (both outermost centres included),
    interpolated bilinearly in between. Source points the canvas does not
    show take the nearest canvas pixel.
    """
    if mode not in ('bilinear', 'nearest'):
        raise ValueError(f"unwarp mode must be 'bilinear' or 'nearest', "
                         f'got {mode!r}')
    (hs, ws), (ho, wo) = grid.src_shapes[index], grid.out_shapes[index]
    if canvas.ndim != 4 or tuple(canvas.shape[-2:]) != (ho, wo):
        raise ValueError(f'canvas must be (N, C, {ho}, {wo}), got '
                         f'{tuple(canvas.shape)}')
    H, W = (hs, ws) if size is None else (int(size[0]), int(size[1]))
    dtype = torch.promote_types(canvas.dtype, grid.grid.dtype)
    device = grid.grid.device
    ny, nx = (max(2, math.ceil((n - 1) / step) + 1) for n in (H, W))
    ys = torch.linspace(0.5, H - 0.5, ny, dtype=dtype, device=device)
    xs = torch.linspace(0.5, W - 0.5, nx, dtype=dtype, device=device)
    lattice = torch.stack(torch.meshgrid(xs * (ws / W), ys * (hs / H),
                                         indexing='xy'),
                          dim=-1).reshape(-1, 2)
    with torch.no_grad(), no_autocast(device):
        zoomed = grid.points_to_zoomed(index, lattice, mode='exact')
        zoomed = zoomed.to(dtype).reshape(1, ny, nx, 2).permute(0, 3, 1, 2)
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


def zoom_features(grid: 'ZoomGrid', features: Tensor,
                  stride: float) -> Tensor:
    """``ZoomGrid.zoom_features``: ``(B, C, H_f, W_f)`` features of the
    uniform canvas -> the same on the zoomed canvas.

    Cell ``(r, c)`` of image ``i`` has its centre at canvas point ``p = ((c
    + 0.5) s, (r + 0.5) s)``; it takes the feature at the uniform canvas
    position of the source point the grid sends ``p`` to, ``grid(p) *
    canvas_i / source_i``, bilinearly (``grid(p)``: the bilinear
    interpolation of the grid between pixel centres).
    """
    if features.ndim != 4 or features.shape[0] != len(grid):
        raise ValueError(f'features must be ({len(grid)}, C, H, W), got '
                         f'{tuple(features.shape)}')
    hf, wf = features.shape[-2:]
    pad_h, pad_w = grid.out_pad_shape
    dtype, device = grid.grid.dtype, grid.grid.device
    with no_autocast(device):
        xs = (torch.arange(wf, dtype=dtype, device=device) + 0.5) * stride
        ys = (torch.arange(hf, dtype=dtype, device=device) + 0.5) * stride
        centres = torch.stack(
            [pixel_to_normalized(xs, pad_w)[None, :].expand(hf, -1),
             pixel_to_normalized(ys, pad_h)[:, None].expand(-1, wf)],
            dim=-1)[None].expand(len(grid), -1, -1, -1)
        source = F.grid_sample(grid.grid.permute(0, 3, 1, 2), centres,
                               mode='bilinear', padding_mode='border',
                               align_corners=False)
        # source pixels -> uniform canvas pixels, per image and axis
        per_pixel = torch.tensor([grid.uniform_scale(i)
                                  for i in range(len(grid))],
                                 dtype=dtype, device=device)
        uniform = source / per_pixel[:, :, None, None]
        where = torch.stack(
            [pixel_to_normalized(uniform[:, 0], stride * wf),
             pixel_to_normalized(uniform[:, 1], stride * hf)], dim=-1)
    return threaded_grid_sample(features, where.to(features.dtype),
                                mode='bilinear', padding_mode='border',
                                align_corners=False)


def unzoom_features(grid: 'ZoomGrid', features: Tensor, stride: float,
                    step: float) -> Tensor:
    """``ZoomGrid.unzoom_features``: ``(B, C, H_f, W_f)`` features of the
    zoomed canvas -> the same on the uniform canvas.

    Cell ``(r, c)`` of image ``i`` has its centre at canvas pixel ``((c +
    0.5) s, (r + 0.5) s)`` of the *uniform* resize, which shows the source
    point ``p`` there; it takes the feature at the zoomed canvas position
    of ``p``, bilinearly. That position is the exact inverse
    (``points_to_zoomed(mode='exact')``) on a lattice of every ``step``-th
    canvas pixel (``ZoomGrid.uniform_inverse``: computed once per grid for
    all levels), bilinear in between.
    """
    if features.ndim != 4 or features.shape[0] != len(grid):
        raise ValueError(f'features must be ({len(grid)}, C, H, W), got '
                         f'{tuple(features.shape)}')
    hf, wf = features.shape[-2:]
    lattice = grid.uniform_inverse(step, (hf * stride, wf * stride))
    ny, nx = lattice.shape[-2:]
    dtype = lattice.dtype
    with torch.no_grad(), no_autocast(lattice.device):
        xs = (torch.arange(wf, dtype=dtype, device=lattice.device)
              + 0.5) * (stride * 2.0 / (step * (nx - 1))) - 1.0
        ys = (torch.arange(hf, dtype=dtype, device=lattice.device)
              + 0.5) * (stride * 2.0 / (step * (ny - 1))) - 1.0
        cells = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                            dim=-1)[None].expand(len(grid), -1, -1, -1)
        zoomed = F.grid_sample(lattice, cells, mode='bilinear',
                               align_corners=True)
        where = torch.stack(
            [pixel_to_normalized(zoomed[:, 0], stride * wf),
             pixel_to_normalized(zoomed[:, 1], stride * hf)], dim=-1)
    return threaded_grid_sample(features, where.to(features),
                                mode='bilinear', padding_mode='border',
                                align_corners=False)


def uniform_inverse(grid: 'ZoomGrid', step: float, ny: int,
                    nx: int) -> Tensor:
    """``(B, 2, ny, nx)`` zoomed canvas positions of the source points that
    the uniform resize shows at canvas points ``(k step, l step)``, ``0 <=
    k < nx``, ``0 <= l < ny`` (the exact inverse, no gradient)."""
    dtype, device = grid.grid.dtype, grid.grid.device
    with torch.no_grad(), no_autocast(device):
        xs = torch.arange(nx, dtype=dtype, device=device) * step
        ys = torch.arange(ny, dtype=dtype, device=device) * step
        points = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                             dim=-1).reshape(-1, 2)
        out = []
        for i in range(len(grid)):
            source = points * points.new_tensor(grid.uniform_scale(i))
            zoomed = grid.points_to_zoomed(i, source, mode='exact')
            out.append(zoomed.reshape(ny, nx, 2).permute(2, 0, 1))
    return torch.stack(out)
