"""ZoomDet's generator: OffsetNet's offsets (or axis densities) -> grid."""
import math
from typing import List, Optional, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from torch import Tensor

from ...structures import ZoomGrid
from .base import ZoomGenerator, ZoomLayout, cells_per_image


@MODELS.register_module()
class OffsetFieldGenerator(ZoomGenerator):
    """The paper's zoom (sec. 3.2-3.3): a network (``OffsetNet``) predicts
    a field on the small input, read as offsets or axis densities.

    Args:
        offset_net: config of the network; its output ``(B, 2, n, m)``
            covers ``out_stride`` small pixels per cell (OffsetNet's
            attribute), or the whole padded canvas when it has none.
        field: ``'offsets'`` (the paper): offsets ``(du, dv)`` added to the
            uniform grid (``ZoomGrid.from_offsets``). ``'separable'``: log
            sampling densities, the first averaged over rows into one per
            column, the second over columns into one per row, bounded to
            ``[1 / max_axis_zoom, max_axis_zoom]`` (``tanh``):
            ``ZoomGrid.from_axis_densities``, fold-free and shear-free, so
            a zoomed box is still a tight box, at the price of zooming
            whole rows and columns. Both start at the uniform grid (a zero
            output).
        max_axis_zoom: the largest magnification along one axis of the
            ``'separable'`` field (> 1).
        offset_jitter: config of a module (e.g. ``RandomOffsets``) whose
            offsets are added to the network's in training only: a random
            smooth warp on top of the learned zoom. ``None``: none.
    """

    def __init__(self, offset_net: dict = dict(type='OffsetNet'),
                 field: str = 'offsets', max_axis_zoom: float = 4.0,
                 offset_jitter: Optional[dict] = None) -> None:
        super().__init__()
        if field not in ('offsets', 'separable'):
            raise ValueError("OffsetFieldGenerator field must be 'offsets' "
                             f"or 'separable', got {field!r}")
        if not max_axis_zoom > 1:
            raise ValueError('OffsetFieldGenerator max_axis_zoom must be > 1,'
                             f' got {max_axis_zoom}')
        if field == 'separable' and offset_jitter is not None:
            raise ValueError('offset_jitter adds offsets: use it with '
                             "field='offsets'")
        self.offset_net = MODELS.build(offset_net)
        self.offset_jitter: Optional[nn.Module] = None if offset_jitter is \
            None else MODELS.build(offset_jitter)
        self.field = field
        self.max_axis_zoom = float(max_axis_zoom)

    @property
    def image_network(self) -> nn.Module:
        return self.offset_net

    def init_weights(self) -> None:
        """The offset network's own init (its ``pretrained`` trunk)."""
        if hasattr(self.offset_net, 'init_weights'):
            self.offset_net.init_weights()

    def forward(self, small: Tensor, layout: ZoomLayout,
                samples: Optional[Sequence[DetDataSample]] = None,
                training: bool = False) -> ZoomGrid:
        cells = self.offset_cells(small, layout.small_shapes, training)
        return self.make_grid(cells, layout)

    def offset_cells(self, small: Tensor, small_shapes: Sequence[Tuple[int,
                                                                       int]],
                     training: bool) -> List[Tensor]:
        """Each image's ``(2, n_i, m_i)`` network output over its own cells
        (``offset_jitter`` added in training; ``cells_per_image``)."""

        def run(x: Tensor) -> Tensor:
            out = self.offset_net(x)
            if training and self.offset_jitter is not None:
                out = out + F.interpolate(
                    self.offset_jitter(x), size=out.shape[-2:],
                    mode='bilinear', align_corners=False)
            return out

        return cells_per_image(run, self.offset_net, small, small_shapes)

    def make_grid(self, cells: Sequence[Tensor],
                  layout: ZoomLayout) -> ZoomGrid:
        """The batch's grid from each image's cells (``offset_cells``), read
        as ``field`` says. A cell spans ``downsample x out_stride`` canvas
        pixels from the image's top-left corner, whatever the batch's
        padding; beyond its valid canvas the field is held constant."""
        src_shapes, canvas_shapes = layout.src_shapes, layout.canvas_shapes
        stride = getattr(self.offset_net, 'out_stride', None)
        pad_h, pad_w = layout.canvas_pad
        if stride is None:  # cells span the padded canvas (offset_cells)
            out_h, out_w = cells[0].shape[-2:]
            scale = (pad_h / out_h, pad_w / out_w)
        else:
            scale = (layout.downsample * stride, ) * 2

        def to_pixels(values: Tensor, size: Tuple[int, ...],
                      pad: Tuple[int, ...]) -> Tensor:
            """``(C, *cells)`` -> ``(C, *pad)``: bilinear over the cells,
            cropped to the valid ``size``, edge values beyond it."""
            mode = 'linear' if values.ndim == 2 else 'bilinear'
            dense = F.interpolate(values[None], scale_factor=scale[-len(
                size):], mode=mode, align_corners=False,
                recompute_scale_factor=False)[0]
            dense = dense[(slice(None), ) + tuple(slice(0, n) for n in size)]
            gap = [p - n for p, n in zip(pad, dense.shape[1:])]
            if not any(gap):
                return dense
            widths = [w for g in reversed(gap) for w in (0, g)]
            return F.pad(dense[None], widths, mode='replicate')[0]

        if self.field == 'separable':
            bound = math.log(self.max_axis_zoom)
            dx, dy = [], []
            for c, (h, w) in zip(cells, canvas_shapes):
                log_x = bound * torch.tanh(c[0].mean(dim=0))
                log_y = bound * torch.tanh(c[1].mean(dim=1))
                dx.append(to_pixels(log_x.exp()[None], (w, ), (pad_w, ))[0])
                dy.append(to_pixels(log_y.exp()[None], (h, ), (pad_h, ))[0])
            return ZoomGrid.from_axis_densities(
                torch.stack(dx), torch.stack(dy), src_shapes, canvas_shapes,
                out_pad_shape=layout.canvas_pad)
        if stride is None:
            dense = F.interpolate(torch.stack(list(cells)),
                                  size=layout.canvas_pad, mode='bilinear',
                                  align_corners=False)
        else:
            dense = torch.stack([to_pixels(c, (h, w), (pad_h, pad_w))
                                 for c, (h, w) in zip(cells, canvas_shapes)])
        return ZoomGrid.from_offsets(dense, src_shapes, canvas_shapes,
                                     out_pad_shape=layout.canvas_pad)
