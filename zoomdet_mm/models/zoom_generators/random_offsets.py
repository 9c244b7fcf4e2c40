"""RandomOffsets: random smooth warps in training, the identity at test."""
from typing import Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F
from mmdet.registry import MODELS
from torch import Tensor


@MODELS.register_module()
class RandomOffsets(nn.Module):
    """Stands where ``OffsetNet`` does and learns nothing: in training each
    image gets a random smooth offset field, at test zero offsets (the
    uniform resize).

    It is the control of the learned zoom: the detector then trains on
    randomly warped canvases with boxes moved by the same transform, a
    geometric augmentation, so a ZoomDet gain beyond this row is the
    magnification's and not the augmentation's.

    The field is Gaussian noise on a coarse ``cells`` lattice upsampled
    bicubically, in ``ZoomGrid.from_offsets``'s unit (a fraction of half
    the source side): ``std=0.015`` moves samples by about 11 source px
    across a 1536 px wide frame. The numbers come from a generator of its
    own, so the detector's random stream (RPN sampling, say) is the same
    as without it.

    Args:
        std: standard deviation of the offsets at the lattice points.
        cells: ``(rows, columns)`` of the lattice.
        out_stride: the output has ``ceil(H / out_stride)`` x
            ``ceil(W / out_stride)`` cells, like ``OffsetNet``'s.
        seed: of its generator; ``None`` draws one from torch's (seeded)
            global stream at build.
    """

    def __init__(self, std: float = 0.015, cells: Tuple[int, int] = (3, 4),
                 out_stride: int = 8, seed: int = None) -> None:
        super().__init__()
        if std < 0 or min(cells) < 1 or out_stride < 1:
            raise ValueError('RandomOffsets needs std >= 0, cells >= 1 and '
                             f'out_stride >= 1, got std={std}, '
                             f'cells={cells}, out_stride={out_stride}')
        self.std, self.cells, self.out_stride = std, tuple(cells), out_stride
        if seed is None:
            seed = int(torch.randint(2**62, ()))
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, images: Tensor) -> Tensor:
        """``(B, C, H, W)`` -> ``(B, 2, ceil(H / s), ceil(W / s))``."""
        b, _, h, w = images.shape
        s = self.out_stride
        size = (-(-h // s), -(-w // s))
        if not self.training or self.std == 0:
            return images.new_zeros(b, 2, *size)
        noise = torch.randn(b, 2, *self.cells, generator=self.generator)
        field = F.interpolate(noise * self.std, size=size, mode='bicubic',
                              align_corners=True)
        return field.to(device=images.device, dtype=images.dtype)
