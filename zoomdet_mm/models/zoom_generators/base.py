"""The zoom generator interface: a registered module that makes the batch's
``ZoomGrid`` (docs/design.md sec. 5)."""
import math
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Tuple

import torch.nn as nn
from mmdet.structures import DetDataSample
from mmengine.model import BaseModule
from torch import Tensor

from ...structures import ZoomGrid

Shape = Tuple[int, int]


@dataclass(frozen=True)
class ZoomLayout:
    """Where each image of a batch lives, as the generator needs it.

    Attributes:
        src_shapes: valid source ``(h, w)`` of each image (source pixels,
            where its GT boxes are while the grid is made).
        canvas_shapes: valid canvas ``(h, w)`` of each image.
        canvas_pad: ``(H, W)`` of the padded canvas batch.
        small_shapes: valid ``(h, w)`` of each image in the small input.
        downsample: canvas pixels per pixel of the small input.
    """
    src_shapes: List[Shape]
    canvas_shapes: List[Shape]
    canvas_pad: Shape
    small_shapes: List[Shape]
    downsample: float


class ZoomGenerator(BaseModule):
    """Base of the zoom generators: ``forward(small, layout, samples,
    training) -> ZoomGrid``.

    ``small`` is the ``(B, C, h, w)`` uniform, normalised copy of the batch
    (``ZoomDetDataPreprocessor.make_offset_input``), image ``i`` in its
    top-left ``layout.small_shapes[i]``. ``samples`` are the batch's data
    samples with their GT still in source pixels (in training; at test they
    may carry no GT). The grid maps every canvas pixel centre to a source
    position and is differentiable in the generator's parameters. A
    generator whose output does not depend on how the batch is padded or
    composed gives every image the same grid alone or batched.
    """

    @property
    def image_network(self) -> Optional[nn.Module]:
        """The network that runs on ``small`` (its FLOPs are the
        generator's), or None."""
        return None

    def forward(self, small: Tensor, layout: ZoomLayout,
                samples: Optional[Sequence[DetDataSample]] = None,
                training: bool = False) -> ZoomGrid:
        raise NotImplementedError


def cells_per_image(run: Callable[[Tensor], Tensor], network: nn.Module,
                    small: Tensor, small_shapes: Sequence[Shape]
                    ) -> List[Tensor]:
    """Each image's ``(C, n_i, m_i)`` output of ``run`` (the generator's
    network on a small batch) over its own cells.

    An image's output must not depend on what it is batched with. In eval
    mode each group of same-sized images runs on its own unpadded small
    input; in train mode the batch runs at once (batch norm needs its
    statistics) and each image keeps the cells over its own extent. A
    network without an ``out_stride`` attribute (e.g. a stand-in that
    returns a fixed field) runs on the batch, its output spanning the
    padded input: then every image keeps all cells.
    """
    stride = getattr(network, 'out_stride', None)
    if stride is None:
        return list(run(small))
    own = [(math.ceil(h / stride), math.ceil(w / stride))
           for h, w in small_shapes]
    if network.training:
        out = run(small)
        return [out[i, :, :n, :m] for i, (n, m) in enumerate(own)]
    cells: List[Optional[Tensor]] = [None] * len(small_shapes)
    for shape in dict.fromkeys(small_shapes):
        index = [i for i, s in enumerate(small_shapes) if s == shape]
        # one group of all images (the usual batch) is a view, not a copy
        # (ZoomDet-rb's input is a 34 MB feature level at 800 x 1333)
        group = small if len(index) == len(small_shapes) else small[index]
        out = run(group[:, :, :shape[0], :shape[1]])
        for k, i in enumerate(index):
            cells[i] = out[k]
    return cells
