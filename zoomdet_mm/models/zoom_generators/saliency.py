"""The saliency sampler of Recasens et al. (ECCV 2018): a network's
saliency map, attracted into a grid."""
from typing import Optional, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from torch import Tensor

from ...structures import ZoomGrid, attraction
from .base import ZoomGenerator, ZoomLayout, cells_per_image

Shape = Tuple[int, int]

#: Smallest saliency handed to ``attraction``: a softmax can underflow to
#: 0 far from a sharp peak, and a lattice neighbourhood of zeros has no
#: weighted mean (``attraction`` refuses it). Far below ``1 / (m n)``.
SALIENCY_FLOOR = 1e-12


def check_lattice(lattice: Sequence[int], fwhm: float,
                  owner: str) -> Tuple[int, int]:
    """``(m, n)`` as ints, both >= 2, and ``fwhm > 0``, or a ValueError
    naming ``owner``."""
    if len(lattice) != 2 or any(int(s) != s or s < 2 for s in lattice):
        raise ValueError(f'{owner} lattice must be (rows, cols), each an '
                         f'integer >= 2, got {lattice}')
    if not fwhm > 0:
        raise ValueError(f'{owner} fwhm must be > 0 (lattice cells), got '
                         f'{fwhm}')
    return int(lattice[0]), int(lattice[1])


def lattice_grid(saliency: Tensor, fwhm: float, separable: bool,
                 layout: ZoomLayout, padding: str = 'replicate') -> ZoomGrid:
    """``(B, m, n)`` positive saliency -> the batch's grid: ``attraction``,
    then ``ZoomGrid.from_lattice`` over each image's valid source and
    canvas."""
    positions = attraction(saliency, fwhm, separable, padding)
    return ZoomGrid.from_lattice(positions, layout.src_shapes,
                                 layout.canvas_shapes, layout.canvas_pad)


@MODELS.register_module()
class SaliencyGenerator(ZoomGenerator):
    """Recasens et al.'s saliency sampler: a network's saliency, a softmax
    over a coarse lattice, and the attraction of a fixed Gaussian
    (``structures.saliency.attraction``).

    The network (by default the same trunk as ZoomDet's ``OffsetNet``,
    with one output channel) runs on the small input; each image's logits
    are read at its ``m x n`` lattice nodes, node ``(r, c)`` at the
    fraction ``(c / (n - 1), r / (m - 1))`` of its valid small image
    (edges included; bilinear over the cell centres, edge cells held
    beyond them), and a softmax over the ``m n`` nodes gives the
    saliency. ``OffsetNet``'s last convolution starts at zero: a constant
    saliency, the uniform grid.

    Args:
        saliency_net: config of the network, ``(B, C, h, w) -> (B, 1,
            h', w')`` logits, ``out_stride`` small pixels per output cell
            (``OffsetNet``'s attribute), or spanning the padded small
            input when it has none.
        lattice: ``(m, n)`` rows and columns of the lattice (FOVEA's 31 x
            51 for a landscape canvas; Recasens used 31 x 31).
        fwhm: full width at half maximum of the attraction kernel, in
            lattice cells (Recasens: 13 for 31 cells).
        separable: attract each axis by the saliency's marginal (FOVEA's
            separable warp: rows and columns stay straight, boxes stay
            boxes) instead of the 2-D attraction.
    """

    def __init__(self, saliency_net: dict = dict(type='OffsetNet',
                                                 out_channels=1),
                 lattice: Tuple[int, int] = (31, 51), fwhm: float = 13.0,
                 separable: bool = False) -> None:
        super().__init__()
        self.lattice = check_lattice(lattice, fwhm, 'SaliencyGenerator')
        self.fwhm = float(fwhm)
        self.separable = bool(separable)
        self.saliency_net = MODELS.build(saliency_net)

    @property
    def image_network(self) -> nn.Module:
        return self.saliency_net

    def init_weights(self) -> None:
        """The saliency network's own init (its ``pretrained`` trunk and
        its zero last convolution)."""
        if hasattr(self.saliency_net, 'init_weights'):
            self.saliency_net.init_weights()

    def forward(self, small: Tensor, layout: ZoomLayout,
                samples: Optional[Sequence[DetDataSample]] = None,
                training: bool = False) -> ZoomGrid:
        logits = self.lattice_logits(small, layout.small_shapes)
        with torch.autocast(device_type=small.device.type, enabled=False):
            flat = logits.flatten(1).float()
            saliency = torch.softmax(flat, dim=1).view_as(logits)
            saliency = saliency.clamp(min=SALIENCY_FLOOR)
        return lattice_grid(saliency, self.fwhm, self.separable, layout)

    def lattice_logits(self, small: Tensor,
                       small_shapes: Sequence[Shape]) -> Tensor:
        """``(B, m, n)`` logits of each image at its own lattice nodes.

        Each image's network cells come from ``cells_per_image`` (its
        output does not depend on what it is batched with); they span
        ``out_stride`` small pixels each, or the padded small input for a
        network without ``out_stride``.
        """
        cells = cells_per_image(self._run, self.saliency_net, small,
                                small_shapes)
        stride = getattr(self.saliency_net, 'out_stride', None)
        if stride is None:
            pad = tuple(small.shape[-2:])
            return torch.stack([self._at_nodes(c, shape, pad)
                                for c, shape in zip(cells, small_shapes)])
        return torch.stack([
            self._at_nodes(c, shape, (c.shape[-2] * stride,
                                      c.shape[-1] * stride))
            for c, shape in zip(cells, small_shapes)])

    def _run(self, x: Tensor) -> Tensor:
        out = self.saliency_net(x)
        if out.ndim != 4 or out.shape[1] != 1:
            raise ValueError(
                'SaliencyGenerator needs a one-channel saliency network '
                f'output (B, 1, h, w), got {tuple(out.shape)}: give '
                "saliency_net=dict(type='OffsetNet', out_channels=1)")
        return out

    def _at_nodes(self, cells: Tensor, valid: Shape,
                  extent: Shape) -> Tensor:
        """``(1, h', w')`` cells spanning ``extent`` small pixels from the
        image's top-left -> ``(m, n)`` bilinear values at the lattice
        nodes over the ``valid`` ``(h, w)`` small pixels."""
        m, n = self.lattice
        (h, w), (eh, ew) = valid, extent
        with torch.autocast(device_type=cells.device.type, enabled=False):
            cells = cells.float()
            xs = torch.linspace(0, w, n, dtype=cells.dtype,
                                device=cells.device) * (2.0 / ew) - 1.0
            ys = torch.linspace(0, h, m, dtype=cells.dtype,
                                device=cells.device) * (2.0 / eh) - 1.0
            where = torch.stack(torch.meshgrid(xs, ys, indexing='xy'),
                                dim=-1)[None]
            # align_corners=False: -1 / +1 are the edges of the extent
            return F.grid_sample(cells[None], where, mode='bilinear',
                                 padding_mode='border',
                                 align_corners=False)[0, 0]
