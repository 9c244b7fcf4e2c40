"""The source batch: mmdet's cast, pad and stack, with the normalisation
held back until after the resampling."""
import math
from contextlib import contextmanager
from typing import Iterator, List, Optional, Sequence, Tuple

import torch
from mmdet.models.data_preprocessors import DetDataPreprocessor
from mmdet.models.utils.misc import samplelist_boxtype2tensor
from torch import Tensor

Shape = Tuple[int, int]


def padded_shape(shape: Shape, divisor: int) -> Shape:
    """``(h, w)`` rounded up to multiples of ``divisor`` (mmdet's
    ``pad_size_divisor``)."""
    return tuple(int(math.ceil(s / divisor)) * divisor for s in shape)


def is_packed_uint8(inputs) -> bool:
    """Whether ``inputs`` is what mmdet's pipelines pack: a non-empty list
    of ``(C, h, w)`` uint8 images with one channel count."""
    return (isinstance(inputs, list) and bool(inputs)
            and all(isinstance(t, Tensor) and t.dtype == torch.uint8
                    and t.ndim == 3 for t in inputs)
            and len({t.shape[0] for t in inputs}) == 1)


class SourceBatchPreprocessor(DetDataPreprocessor):
    """``DetDataPreprocessor`` split in two: ``source_batch`` casts, pads
    and stacks the batch (the *source*, raw pixel values), and
    ``normalize`` applies the channel order and normalisation to a
    resampling of it. A per-channel affine map commutes with bilinear
    sampling (its weights sum to one), so normalising after the zoom gives
    the same values on far fewer pixels.

    Args:
        **kwargs: every argument of ``DetDataPreprocessor``.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        # CPU memory for the float source batch, reused (_source_memory)
        self._source_workspace: Optional[Tensor] = None

    def source_batch(self, data: dict, training: bool,
                     keep_source: bool = False
                     ) -> Tuple[dict, Optional[List[Tensor]]]:
        """The parent's forward without channel conversion, normalisation
        or batch augments: the padded, stacked source in float, each
        sample's ``batch_input_shape`` / ``pad_shape``, boxes as tensors,
        masks and semantic maps padded; and the packed uint8 images the
        batch was cast from (on its device), ``None`` where it was not.

        A list of uint8 images (what mmdet's pipelines pack) is copied into
        one float batch, the cast, padding and stacking in one pass on its
        device: the parent would cast each full-resolution image, stack the
        floats and pad the batch again, three passes over four times the
        bytes. Padding is never sampled (``ZoomGrid.warp`` clamps to each
        image) but is zeroed: the bilinear taps at an image's edge read it
        with weight 0, and the memory may be reused.

        ``keep_source``: autograd may hold the source until a later
        backward (the warp's gradient w.r.t. the grid reads it), so it gets
        memory of its own.
        """
        if not is_packed_uint8(data['inputs']):
            with self._raw_source():
                return super().forward(data=data, training=training), None
        data = self.cast_data(data)
        inputs, samples = data['inputs'], data['data_samples']
        padded = self.padded((max(t.shape[1] for t in inputs),
                              max(t.shape[2] for t in inputs)))
        batch = self._source_memory(
            (len(inputs), inputs[0].shape[0]) + padded, inputs[0].device,
            keep=keep_source)
        for out, image in zip(batch, inputs):
            h, w = image.shape[-2:]
            out[:, :h, :w].copy_(image)
            out[:, h:].zero_()
            out[:, :h, w:].zero_()
        for sample, image in zip(samples, inputs):
            sample.set_metainfo(dict(
                batch_input_shape=tuple(batch.shape[-2:]),
                pad_shape=self.padded(tuple(image.shape[-2:]))))
        if self.boxtype2tensor:
            samplelist_boxtype2tensor(samples)
        if self.pad_mask and training:
            self.pad_gt_masks(samples)
        if self.pad_seg and training:
            self.pad_gt_sem_seg(samples)
        return {'inputs': batch, 'data_samples': samples}, inputs

    def _source_memory(self, shape: Tuple[int, ...], device: torch.device,
                       keep: bool) -> Tensor:
        """An uninitialised float32 ``shape`` tensor for the source batch.

        On CPU it is a view of memory this preprocessor keeps from call to
        call, unless autograd may hold the source until a later backward
        (``keep``): glibc hands a block this large back to the system when
        it is freed, and a fresh one costs a page fault per page on first
        touch. (CUDA's caching allocator reuses its blocks already.)
        """
        device = torch.device(device)
        if keep or device.type != 'cpu':
            return torch.empty(shape, device=device)
        numel = math.prod(shape)
        if self._source_workspace is None or \
                self._source_workspace.numel() < numel:
            self._source_workspace = torch.empty(numel)
        return self._source_workspace[:numel].view(shape)

    @contextmanager
    def _raw_source(self) -> Iterator[None]:
        """The parent's forward without its channel conversion,
        normalisation and batch augments (cast, padding and stacking only):
        ``normalize`` does the first two after the resampling, on far fewer
        pixels, and the augments follow the zoom."""
        saved = (self._channel_conversion, self._enable_normalize,
                 self.batch_augments)
        self._channel_conversion = self._enable_normalize = False
        self.batch_augments = None
        try:
            yield
        finally:
            (self._channel_conversion, self._enable_normalize,
             self.batch_augments) = saved

    def padded(self, shape: Shape) -> Shape:
        """``(h, w)`` padded to this preprocessor's ``pad_size_divisor``."""
        return padded_shape(shape, self.pad_size_divisor)

    def normalize(self, images: Tensor, shapes: Sequence[Shape]) -> Tensor:
        """``(B, C, H, W)`` resampled raw images -> the channel order and
        normalisation of the parent, with everything outside image ``i``'s
        top-left ``shapes[i]`` set to ``pad_value`` (the parent's padding
        of a normalised batch). ``images`` is a fresh resampling and is
        overwritten (no backward reads a resampling's output)."""
        if self._channel_conversion:
            images = images[:, [2, 1, 0]]
        return self.normalize_converted(images, shapes)

    def normalize_converted(self, images: Tensor,
                            shapes: Sequence[Shape]) -> Tensor:
        """``normalize`` of images already in the model's channel order,
        in place."""
        if not self._enable_normalize:
            return images
        images = images.sub_(self.mean).div_(self.std)
        for i, (h, w) in enumerate(shapes):
            images[i, :, h:, :] = self.pad_value
            images[i, :, :h, w:] = self.pad_value
        return images

    def normalize_offset_input(self, small: Tensor, shapes: Sequence[Shape],
                               ranged: bool) -> Tensor:
        """``normalize`` of a raw generator input
        (``resample_offset_input``): with ``ranged`` its second half, the
        footprint ranges, is reordered alike and divided by ``std`` (a
        range has no mean to remove; 0 stays 0 in the padding)."""
        if not ranged:
            return self.normalize(small, shapes)
        channels = small.shape[1] // 2
        if self._channel_conversion:  # both parts at once: one copy
            small = small[:, [2, 1, 0, 5, 4, 3]]
        self.normalize_converted(small[:, :channels], shapes)
        if self._enable_normalize:
            small[:, channels:].div_(self.std)
        return small
