"""The layout of a grid batch: valid shapes inside padded tensors.

Image ``i`` of a batch occupies the top-left ``src_shapes[i]`` of the
padded source tensor and the top-left ``out_shapes[i]`` of the padded
canvas, each an ``(h, w)`` in pixels. Grid coordinates are computed in at
least float32 with autocast off: a half-precision grid would misplace
samples by more than a pixel on a large source. ``check_boxes`` checks
that box lists match the batch (one ``(N_i, 4)`` tensor per image).
"""
from typing import List, Optional, Sequence, Sized, Tuple, Union

import torch
from torch import Tensor

Shape = Tuple[int, int]
Shapes = Union[Shape, Sequence[Shape]]


def as_shapes(shapes: Shapes, batch_size: Optional[int]) -> List[Shape]:
    """One ``(h, w)`` per image from a single shape or a list of them.

    Raises:
        ValueError: a single shape without ``batch_size``, or a list whose
            length is not ``batch_size``.
    """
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


def padded_shape(out_shapes: Sequence[Shape],
                 out_pad_shape: Optional[Shape]) -> Shape:
    """``(H, W)`` of the padded canvas: ``out_pad_shape``, or by default
    the largest valid canvas of the batch."""
    if out_pad_shape is None:
        out_pad_shape = (max(h for h, _ in out_shapes),
                         max(w for _, w in out_shapes))
    pad_h, pad_w = (int(s) for s in out_pad_shape)
    return pad_h, pad_w


def no_autocast(device: torch.device):
    """The region grid coordinates are computed in: autocast off."""
    return torch.autocast(device_type=device.type, enabled=False)


def check_boxes(grid: Sized, boxes: Sequence[Tensor]) -> None:
    """Raise a ValueError unless ``boxes`` holds one ``(N_i, 4)`` tensor
    per image of ``grid``."""
    if len(boxes) != len(grid):
        raise ValueError(f'{len(boxes)} box tensors given for a batch of '
                         f'{len(grid)} images')
    for b in boxes:
        if b.ndim != 2 or b.shape[1] != 4:
            raise ValueError(f'boxes must be (N, 4), got {tuple(b.shape)}')
