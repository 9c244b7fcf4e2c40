"""Saliency -> sampling positions: the attraction of Recasens et al. (ECCV
2018, eq. 3-4 of the ZoomDet paper), shared by the Saliency, FOVEA and LZU
zoom generators; and the box KDE saliency of FOVEA (Thavamani et al., ICCV
2021).

Positions live on a lattice of ``m x n`` nodes spanning the valid canvas,
node ``(r, c)`` at the fraction ``(c / (n - 1), r / (m - 1))`` of its width
and height, edges included. A position is a fraction of the valid source
(0: its left / top edge, 1: its right / bottom edge), so a uniform saliency
attracts every node to where it already is: the uniform resize.
"""
import math
from typing import Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor


def gaussian_kernel_1d(fwhm: float, dtype: torch.dtype = torch.float32,
                       device=None) -> Tensor:
    """A normalised 1-D Gaussian of full width at half maximum ``fwhm``
    (lattice cells), truncated at 3 standard deviations: ``(2 r + 1,)``."""
    if not fwhm > 0:
        raise ValueError(f'attraction fwhm must be > 0, got {fwhm}')
    sigma = fwhm / (2 * math.sqrt(2 * math.log(2)))
    radius = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=dtype, device=device)
    kernel = torch.exp(-0.5 * (x / sigma)**2)
    return kernel / kernel.sum()


def _padded_coords(n: int, radius: int, dtype, device) -> Tensor:
    """Lattice fractions ``c / (n - 1)`` continued linearly over ``radius``
    nodes of padding each side: ``(n + 2 r,)``."""
    return (torch.arange(-radius, n + radius, dtype=dtype, device=device)
            / (n - 1))


def _pad(values: Tensor, radius: int, dims: Sequence[int],
         padding: str) -> Tensor:
    """``values`` continued by ``radius`` nodes each side along ``dims``:
    the edge node repeated (``'replicate'``) or mirrored about the edge
    node, as often as needed (``'reflect'``)."""
    for dim in dims:
        n = values.shape[dim]
        index = torch.arange(-radius, n + radius, device=values.device)
        if padding == 'replicate':
            index = index.clamp(0, n - 1)
        else:
            period = 2 * (n - 1)
            index = index.remainder(period)
            index = torch.where(index > n - 1, period - index, index)
        values = values.index_select(dim, index)
    return values


def _attract_1d(weight: Tensor, kernel: Tensor, padding: str) -> Tensor:
    """``(B, n)`` positive weights -> ``(B, n)`` attracted fractions."""
    r = kernel.numel() // 2
    n = weight.shape[-1]
    padded = _pad(weight, r, (1, ), padding)[:, None]
    coords = _padded_coords(n, r, weight.dtype, weight.device)
    k = kernel.to(weight.dtype).view(1, 1, -1)
    num = F.conv1d(padded * coords, k)[:, 0]
    den = F.conv1d(padded, k)[:, 0]
    return num / den


def attraction(saliency: Tensor, fwhm: float, separable: bool = False,
               padding: str = 'replicate') -> Tensor:
    """Attracted lattice positions (Recasens et al. eq. 3-4).

    Each node moves to the saliency-weighted mean of the lattice positions
    around it under a fixed Gaussian kernel, over a padded map:
    ``x = conv(S * P_x, k) / conv(S, k)``, the same for ``y``, then clamped
    to the source. ``separable`` (FOVEA's separable warp) attracts each
    axis by the saliency's marginal along it (the sum over rows for ``x``,
    over columns for ``y``): rows and columns stay straight, so boxes stay
    boxes. Computed in float64 with autocast off (a small lattice; in
    float32 the kernel sums leave a uniform saliency's grid ~1e-6 of the
    image off the uniform one, enough to reorder tied detector scores).

    Args:
        saliency: ``(B, m, n)`` positive saliency on the lattice, ``m, n >=
            2``; its scale does not matter.
        fwhm: the kernel's full width at half maximum, in lattice cells.
        separable: the separable variant.
        padding: how the map continues beyond the lattice: ``'replicate'``
            (Recasens) or ``'reflect'`` (FOVEA's anti-crop: a peak near an
            edge then pulls as much from outside as from inside, so the
            edge nodes stay on the edges and nothing of the image is
            cropped; reflected again where the kernel is wider than the
            lattice).

    Returns:
        ``(B, m, n, 2)`` positions ``(x, y)``, fractions of the valid
        source in ``[0, 1]``, in ``promote(saliency.dtype, float32)``; a
        constant saliency gives the lattice itself.
    """
    if padding not in ('replicate', 'reflect'):
        raise ValueError("attraction padding must be 'replicate' or "
                         f"'reflect', got {padding!r}")
    if saliency.ndim != 3 or min(saliency.shape[1:]) < 2:
        raise ValueError('saliency must be (B, m, n) with m, n >= 2, got '
                         f'{tuple(saliency.shape)}')
    if not bool(torch.isfinite(saliency).all()) or not bool(
            (saliency > 0).all()):
        raise ValueError('saliency must be positive and finite (a softmax '
                         'or a KDE plus a uniform floor)')
    out_dtype = torch.promote_types(saliency.dtype, torch.float32)
    dtype = torch.float64
    b, m, n = saliency.shape
    kernel = gaussian_kernel_1d(fwhm, dtype, saliency.device)
    with torch.autocast(device_type=saliency.device.type, enabled=False):
        positions = _attract(saliency.to(dtype), kernel, separable, padding)
    return positions.to(out_dtype)


def _attract(saliency: Tensor, kernel: Tensor, separable: bool,
             padding: str) -> Tensor:
    b, m, n = saliency.shape
    dtype = saliency.dtype
    if separable:
        x = _attract_1d(saliency.sum(dim=1), kernel, padding)[
            :, None, :].expand(b, m, n)
        y = _attract_1d(saliency.sum(dim=2), kernel, padding)[
            :, :, None].expand(b, m, n)
    else:
        r = kernel.numel() // 2
        padded = _pad(saliency, r, (1, 2), padding)[:, None]
        px = _padded_coords(n, r, dtype, saliency.device)[None, :]
        py = _padded_coords(m, r, dtype, saliency.device)[:, None]
        k2 = (kernel[:, None] * kernel[None, :])[None, None]
        den = F.conv2d(padded, k2)[:, 0]
        x = F.conv2d(padded * px, k2)[:, 0] / den
        y = F.conv2d(padded * py, k2)[:, 0] / den
    return torch.stack([x, y], dim=-1).clamp(0.0, 1.0)


def box_kde(boxes: Sequence[Tensor], src_shapes: Sequence[Tuple[int, int]],
            lattice: Tuple[int, int], bandwidth: Tensor,
            amplitude: Tensor) -> Tensor:
    """FOVEA's KDE saliency of boxes on the lattice: ``1 + a * sum_b
    g_b``, one unnormalised Gaussian ``g_b`` (peak 1) per box at its
    centre with per-axis variance ``bandwidth * box size`` (source pixels
    squared), plus the uniform floor 1.

    Args:
        boxes: per image ``(N_i, 4)`` xyxy boxes in source pixels.
        src_shapes: per image the valid source ``(h, w)``.
        lattice: ``(m, n)`` nodes over each image (source fractions
            ``c / (n - 1)``, ``r / (m - 1)``).
        bandwidth: scalar tensor, source pixels (> 0).
        amplitude: scalar tensor (>= 0).

    Returns:
        ``(B, m, n)`` saliency (differentiable in bandwidth and amplitude).
    """
    m, n = lattice
    dtype = torch.promote_types(bandwidth.dtype, torch.float32)
    out = []
    for b, (h, w) in zip(boxes, src_shapes):
        b = b.detach().to(device=bandwidth.device, dtype=dtype).reshape(-1, 4)
        xs = torch.linspace(0, w, n, dtype=dtype, device=bandwidth.device)
        ys = torch.linspace(0, h, m, dtype=dtype, device=bandwidth.device)
        size = (b[:, 2:] - b[:, :2]).clamp(min=1.0)            # (N, 2)
        centre = (b[:, :2] + b[:, 2:]) / 2
        var = bandwidth * size                                 # (N, 2)
        gx = torch.exp(-0.5 * (xs[None] - centre[:, :1])**2 / var[:, :1])
        gy = torch.exp(-0.5 * (ys[None] - centre[:, 1:])**2 / var[:, 1:])
        kde = torch.einsum('km,kn->mn', gy, gx)
        out.append(1.0 + amplitude * kde)
    return torch.stack(out)
