"""ZoomDetDataPreprocessor: zooms every batch before any mmdet detector."""
import copy
import functools
import math
import weakref
from contextlib import contextmanager
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from mmdet.models.data_preprocessors import DetDataPreprocessor
from mmdet.models.utils.misc import samplelist_boxtype2tensor
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import BaseBoxes
from mmdet.structures.mask import BitmapMasks, PolygonMasks
from mmengine.structures import InstanceData
from torch import Tensor

from ...structures import ZoomGrid, original_box_ratios
from ..utils.grid_binding import FeatureZoomRequest
from ..zoom_generators import ZoomLayout

Shape = Tuple[int, int]

#: The metainfo keys of the canvas that the zoom rewrites; their source
#: values are kept under ``zoom_source_meta`` and restored on prediction.
_CANVAS_KEYS = ('img_shape', 'pad_shape', 'batch_input_shape',
                'scale_factor', 'ori_shape')

_NO_HOOK = ('ZoomDetDataPreprocessor zooms the images, but no BoxWarpHook is '
            'attached to the detector, so {what}. Add '
            "custom_hooks = [dict(type='BoxWarpHook')] to the config (mmdet's "
            'tools/train.py and tools/test.py), or call '
            'zoomdet_mm.attach(model) after init_detector / before '
            'DetInferencer use, or set '
            'data_preprocessor.enabled=False for the plain detector. '
            "mmdet's analysis_tools/get_flops.py and benchmark.py call the "
            "detector outside the Runner's hooks: run the plugin's "
            'tools/analysis/get_flops.py (which counts the zoom too) and '
            'tools/analysis/benchmark.py instead, with the same arguments.')

#: What the zoom generator's input can be (``offset_input``).
OFFSET_INPUTS = ('area', 'area_range', 'point')
_NO_IMG_SHAPE = ("ZoomDetDataPreprocessor needs each data sample's img_shape "
                 '(the valid image inside the padded batch) to zoom it; '
                 'samples {missing} have none. Pack it with PackDetInputs '
                 "(keep 'img_shape' in its meta_keys), or set it with "
                 'sample.set_metainfo(dict(img_shape=(h, w))).')

_NONDETERMINISTIC = (
    'torch.use_deterministic_algorithms(True) (mmengine: randomness='
    "dict(deterministic=True)) is set, but the zoom's training step on "
    '{device} backpropagates through grid_sample, which has no '
    'deterministic CUDA backward: PyTorch would stop at the first '
    'backward. Set model.data_preprocessor.detection_grad=False (the '
    'detection loss then does not reach the offsets through the warp), or '
    'randomness=dict(deterministic=False), or '
    'torch.use_deterministic_algorithms(True, warn_only=True).')

#: Added to the global seed for the zoom modules' own random stream, so that
#: building them leaves the detector's initialisation untouched.
ZOOM_SEED_OFFSET = 0x200D


@contextmanager
def zoom_random_stream() -> Iterator[None]:
    """Run a block on a random stream of its own (CPU), derived from the
    global seed, and give the global stream back untouched afterwards.

    The zoom modules are built (and initialised) before the detector's
    backbone; drawing their weights from the global stream would shift
    every detector weight after them, so a uniform and a ZoomDet config
    with the same seed would not start from the same detector.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed((torch.initial_seed() + ZOOM_SEED_OFFSET)
                          % (2**63))
        yield


class PendingZoomRatios:
    """A sample's differentiable zoom ratios, waiting for the loss.

    mmdet deep-copies data samples inside some detectors (Faster R-CNN's
    RPN), and a tensor in the middle of a graph cannot be deep-copied;
    copies share this holder instead.
    """

    def __init__(self, ratios: Tensor) -> None:
        self.ratios = ratios

    def __deepcopy__(self, memo: dict) -> 'PendingZoomRatios':
        return self


def _box_tensor(boxes) -> Tensor:
    return boxes.tensor if isinstance(boxes, BaseBoxes) else boxes


def _like(boxes, tensor: Tensor):
    """``tensor`` in the box type of ``boxes`` (Tensor or BaseBoxes)."""
    return type(boxes)(tensor) if isinstance(boxes, BaseBoxes) else tensor


@MODELS.register_module()
class ZoomDetDataPreprocessor(DetDataPreprocessor):
    """mmdet's ``DetDataPreprocessor`` followed by the ZoomDet zoom.

    After the parent has padded and stacked the batch (the *source*, kept
    un-normalised), a uniform copy downsampled by ``downsample`` goes to
    the ``zoom_generator`` (ZoomDet's: ``OffsetNet`` and its offsets),
    which returns a ``ZoomGrid`` from the canvas to the source, and the
    source is warped onto the canvas the detector sees. Normalisation
    (``mean`` / ``std``) runs on the canvas and on the generator's input,
    after resampling: a per-channel
    affine map commutes with bilinear sampling, whose weights sum to one,
    and the source has up to ``(source / canvas)^2`` times more pixels.
    The canvas has the source's shape, or ``zoom_canvas_shape`` from the
    ``ZoomResize`` transform, which keeps a larger source.

    Training: ``gt_instances`` and ``ignored_instances`` boxes move to the
    canvas (corner-aligned, ``box_transform``), and each sample keeps the
    differentiable zoom ratios of its GT boxes (``zoom_ratios``) for
    the zoom loss, which the ``BoxWarpHook`` adds to the detector's losses.
    Every sample keeps its one-image ``zoom_grid`` (a view of the batch grid)
    and its source metainfo (``zoom_source_meta``); ``img_shape``,
    ``pad_shape`` and ``batch_input_shape`` describe the canvas and
    ``scale_factor`` is ``(1, 1)``, so every head works, and predicts, in
    canvas pixels. The hook maps predictions back to the original image.

    Batch augments run after the zoom, on the canvas.

    Args:
        zoom_generator: config of the zoom generator, a registered module
            that makes the batch's grid from the small copy (and, when it
            says so, the GT): ``OffsetFieldGenerator`` (ZoomDet, the
            default), ``SaliencyGenerator``, ``KDEGenerator`` (FOVEA).
            ``None``: ``OffsetFieldGenerator`` built from ``offset_net``,
            ``field``, ``max_axis_zoom`` and ``offset_jitter``, which are
            its arguments (see it); with a ``zoom_generator`` they must be
            left unset.
        offset_net: config of the offset network (default ``OffsetNet``).
        zoom_loss: config of the loss (``ZoomLoss``).
        downsample: the generator's input is the uniform canvas
            downsampled by this factor (>= 1). 2 keeps the FLOPs of the
            paper's OffsetNet within Table 8's +3.7 % of Faster R-CNN at
            800 x 1333.
        offset_input: how that input is resampled from the source:
            ``'area'`` (each pixel the mean of its footprint in the source,
            so an object smaller than the footprint still shows as a faint
            blob), ``'area_range'`` (that mean, then per channel the range,
            max - min, over the same footprint divided by ``std``: a 4 px
            object in a 6 x 6 footprint keeps its full contrast there;
            twice the channels, so the generator's network takes
            ``in_channels=6``) or ``'point'`` (bilinear at the pixel
            centres, as a plain resize; at a 6x reduction it skips most
            4-12 px objects).
        field: ``'offsets'`` (default) or ``'separable'``.
        max_axis_zoom: the ``'separable'`` field's bound (default 4).
        offset_jitter: a random warp added in training (default none).
        box_transform: ``'nearest'`` (paper) or ``'exact'`` for the GT.
        detection_grad: whether the detection loss trains the offset
            network through the warp (the paper: both losses do). False
            leaves it to the zoom loss alone and saves the backward pass
            through the detector's frozen stem to its input (about a
            quarter of a Faster R-CNN R50 training step on CPU).
        box_space: where the detector's boxes live. ``'zoomed'`` (ZoomDet,
            Saliency, FOVEA here): the GT moves onto the canvas and the
            hook maps predictions back. ``'uniform'`` (LZU, and FOVEA's
            original-space training): the GT and the predictions stay in
            the uniform resize's canvas, and the backbone must be an
            ``LZUBackbone``, which unzooms its features by the inverse
            grid, or the heads FOVEA's (``FoveaFCOSHead``, or
            ``FoveaRPNHead`` with ``FoveaRoIHead``), which map their points,
            anchors, proposals and boxes back (each sample's
            ``zoom_feature_grid``).
        zoom_on: ``'image'`` (default): the generator zooms the pixels.
            ``'features'`` (ZoomDet-rb): the canvas is the uniform resize,
            no generator is built here (``zoom_generator`` and its
            arguments unset), and the backbone, a
            ``FeatureZoomBackbone``, predicts the offsets and zooms its own
            features; it hands the grid back (``place_zoom``), and the GT
            moves then. Needs ``box_space='zoomed'``.
        enabled: False gives the plain parent preprocessor.
        **kwargs: every argument of ``DetDataPreprocessor``.
    """

    def __init__(self,
                 zoom_generator: Optional[dict] = None,
                 offset_net: Optional[dict] = None,
                 zoom_loss: dict = dict(type='ZoomLoss'),
                 downsample: float = 2.0,
                 offset_input: str = 'area',
                 field: Optional[str] = None,
                 max_axis_zoom: Optional[float] = None,
                 offset_jitter: Optional[dict] = None,
                 box_transform: str = 'nearest',
                 detection_grad: bool = True,
                 box_space: str = 'zoomed',
                 zoom_on: str = 'image',
                 enabled: bool = True,
                 batch_augments: Optional[List[dict]] = None,
                 **kwargs) -> None:
        super().__init__(batch_augments=batch_augments, **kwargs)
        if downsample < 1:
            raise ValueError(f'ZoomDetDataPreprocessor downsample must be '
                             f'>= 1, got {downsample}')
        if offset_input not in OFFSET_INPUTS:
            raise ValueError('ZoomDetDataPreprocessor offset_input must be '
                             f'one of {OFFSET_INPUTS}, got {offset_input!r}')
        if box_transform not in ('nearest', 'exact'):
            raise ValueError("ZoomDetDataPreprocessor box_transform must be "
                             f"'nearest' or 'exact', got {box_transform!r}")
        if box_space not in ('zoomed', 'uniform'):
            raise ValueError("ZoomDetDataPreprocessor box_space must be "
                             f"'zoomed' or 'uniform', got {box_space!r}")
        if zoom_on not in ('image', 'features'):
            raise ValueError("ZoomDetDataPreprocessor zoom_on must be "
                             f"'image' or 'features', got {zoom_on!r}")
        legacy = dict(offset_net=offset_net, field=field,
                      max_axis_zoom=max_axis_zoom,
                      offset_jitter=offset_jitter)
        given = sorted(k for k, v in legacy.items() if v is not None)
        if zoom_on == 'features':
            if zoom_generator is not None or given:
                raise ValueError(
                    "ZoomDetDataPreprocessor(zoom_on='features') (ZoomDet-"
                    'rb): the zoom is made by the FeatureZoomBackbone, but '
                    f"{given + (['zoom_generator'] if zoom_generator else [])}"
                    ' are set here: set them to None (a child of a ZoomDet '
                    'config: offset_net=None), and give the field and the '
                    'jitter to FeatureZoomBackbone')
            if box_space != 'zoomed':
                raise ValueError(
                    "ZoomDetDataPreprocessor(zoom_on='features') zooms the "
                    "features, so the boxes are zoomed too: box_space="
                    f"'zoomed', not {box_space!r}")
        elif zoom_generator is None:
            zoom_generator = dict(type='OffsetFieldGenerator', **{
                k: v for k, v in legacy.items() if v is not None})
        elif given:
            raise ValueError(
                f'ZoomDetDataPreprocessor: {given} are the arguments of the '
                'default OffsetFieldGenerator, but zoom_generator='
                f"{zoom_generator.get('type')!r} is given: set them to None "
                '(a child config of a ZoomDet config: offset_net=None, '
                'field=None), or put them inside zoom_generator')
        self.enabled = enabled
        # Disabled, nothing is built: no parameter that DDP
        # (find_unused_parameters=False) would find unused.
        self.zoom_generator: Optional[nn.Module] = None
        self.zoom_loss: Optional[nn.Module] = None
        if enabled:
            if zoom_on == 'image':
                with zoom_random_stream():
                    self.zoom_generator = MODELS.build(zoom_generator)
            self.zoom_loss = MODELS.build(zoom_loss)
        self.downsample = float(downsample)
        self.offset_input_mode = offset_input
        if self.zoom_generator is not None:
            self._check_input_channels(offset_input)
        self.box_transform = box_transform
        self.detection_grad = detection_grad
        self.box_space = box_space
        self.zoom_on = zoom_on
        # checkpoints written before the zoom generators kept the offset
        # network at data_preprocessor.offset_net
        self._register_load_state_dict_pre_hook(_rename_offset_net)
        # (weak reference to the detector, id of its box-warp forward hook)
        self._hook: Optional[Tuple[weakref.ref, int]] = None
        # CPU memory for the float source batch, reused (_source_memory)
        self._source_workspace: Optional[Tensor] = None

    # ------------------------------------------------------------------
    # the box-warp hook: installed by zoomdet_mm.attach, checked here
    # ------------------------------------------------------------------
    def bind_hook(self, detector: Optional[nn.Module],
                  hook_id: Optional[int] = None) -> None:
        """Record the detector forward hook that completes this zoom
        (``attach`` calls it; ``None`` forgets it)."""
        self._hook = None if detector is None else (weakref.ref(detector),
                                                    hook_id)

    @property
    def hook_attached(self) -> bool:
        """Whether the box-warp hook is installed on its detector now: a
        hook dropped by ``handle.remove()`` (or a replaced
        ``_forward_hooks``) reads False."""
        if self._hook is None:
            return False
        detector, hook_id = self._hook[0](), self._hook[1]
        return detector is not None and hook_id in detector._forward_hooks

    def __getstate__(self) -> dict:
        # A weak reference cannot be pickled; an unpickled model needs a new
        # attach() (its hook is there, the binding is not).
        state = super().__getstate__()
        state['_hook'] = None
        state['_source_workspace'] = None
        return state

    def __deepcopy__(self, memo: dict) -> 'ZoomDetDataPreprocessor':
        # A copied detector (e.g. an EMA model) copies its hook too: bind
        # the copy to the copied detector, found in the memo, or (a
        # preprocessor copied alone) to the same detector.
        new = self.__class__.__new__(self.__class__)
        memo[id(self)] = new
        for key, value in self.__dict__.items():
            if key not in ('_hook', '_source_workspace'):
                new.__dict__[key] = copy.deepcopy(value, memo)
        new._hook = None
        new._source_workspace = None
        if self._hook is not None:
            detector = self._hook[0]()
            if detector is not None:
                new.bind_hook(memo.get(id(detector), detector), self._hook[1])
        return new

    def init_weights(self) -> None:
        """mmengine initialises a detector's children that define this:
        without it the offset network's ``pretrained`` would never load
        (the generator's random numbers come from the zoom's own stream)."""
        if hasattr(self.zoom_generator, 'init_weights'):
            with zoom_random_stream():
                self.zoom_generator.init_weights()

    # ------------------------------------------------------------------
    def forward(self, data: dict, training: bool = False) -> dict:
        if not self.enabled:
            return super().forward(data=data, training=training)
        samples = data.get('data_samples')
        if samples is None:
            raise ValueError(_NO_IMG_SHAPE.format(missing='(all: no '
                                                  'data_samples given)'))
        missing = [i for i, s in enumerate(samples) if 'img_shape' not in s]
        if missing:
            raise ValueError(_NO_IMG_SHAPE.format(missing=missing))
        if not self.hook_attached:
            raise RuntimeError(_NO_HOOK.format(
                what='the zoom loss would be dropped' if training else
                'predictions would stay in the zoomed space'))
        data, packed = self._source_batch(data, training)
        inputs, samples = data['inputs'], data['data_samples']
        if training:
            self.check_deterministic(inputs.device)
        inputs = self.zoom(inputs, samples, training, packed)
        # batch augments (e.g. BatchSyncRandomResize) see the canvas and
        # its boxes, as they see the plain detector's input
        if training and self.batch_augments is not None:
            for augment in self.batch_augments:
                inputs, samples = augment(inputs, samples)
        return {'inputs': inputs, 'data_samples': samples}

    def _source_batch(self, data: dict, training: bool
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
        """
        inputs = data['inputs']
        if not (isinstance(inputs, list) and inputs
                and all(isinstance(t, Tensor) and t.dtype == torch.uint8
                        and t.ndim == 3 for t in inputs)
                and len({t.shape[0] for t in inputs}) == 1):
            with self._raw_source():
                return super().forward(data=data, training=training), None
        data = self.cast_data(data)
        inputs, samples = data['inputs'], data['data_samples']
        padded = self._padded((max(t.shape[1] for t in inputs),
                               max(t.shape[2] for t in inputs)))
        batch = self._source_memory(
            (len(inputs), inputs[0].shape[0]) + padded, inputs[0].device,
            keep=training and self.detection_grad)
        for out, image in zip(batch, inputs):
            h, w = image.shape[-2:]
            out[:, :h, :w].copy_(image)
            out[:, h:].zero_()
            out[:, :h, w:].zero_()
        for sample, image in zip(samples, inputs):
            sample.set_metainfo(dict(
                batch_input_shape=tuple(batch.shape[-2:]),
                pad_shape=self._padded(tuple(image.shape[-2:]))))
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
        (``keep``: the warp's gradient w.r.t. the grid reads it). glibc
        hands a block this large (84 MB for four 1536 x 1152 frames) back
        to the system when it is freed, and a fresh one costs a page fault
        per 4 KB on first touch: the cast into new memory took about
        twice as long as into reused memory here. (CUDA's caching
        allocator reuses its blocks already.)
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

    def check_deterministic(self, device: torch.device) -> None:
        """Fail before the first step, with the fixes, where deterministic
        algorithms are demanded but the warp's backward has none (CUDA
        ``grid_sample``; CPU's is deterministic)."""
        if (torch.device(device).type == 'cuda' and self.detection_grad
                and torch.are_deterministic_algorithms_enabled()
                and not torch.is_deterministic_algorithms_warn_only_enabled()):
            raise RuntimeError(_NONDETERMINISTIC.format(device=device))

    def normalize(self, images: Tensor, shapes: Sequence[Shape]) -> Tensor:
        """``(B, C, H, W)`` resampled raw images -> the channel order and
        normalisation of the parent, with everything outside image ``i``'s
        top-left ``shapes[i]`` set to ``pad_value`` (the parent's padding
        of a normalised batch). ``images`` is a fresh resampling and is
        overwritten (no backward reads a resampling's output)."""
        if self._channel_conversion:
            images = images[:, [2, 1, 0]]
        return self._normalize_converted(images, shapes)

    def _normalize_converted(self, images: Tensor,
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

    def _padded(self, shape: Shape) -> Shape:
        d = self.pad_size_divisor
        return tuple(int(math.ceil(s / d)) * d for s in shape)

    def _small_shapes(self, canvas_shapes: Sequence[Shape]) -> List[Shape]:
        """The valid extent of each image in the offset network's input."""
        d = self.downsample
        return [(max(2, math.ceil(h / d)), max(2, math.ceil(w / d)))
                for h, w in canvas_shapes]

    def _check_input_channels(self, mode: str) -> None:
        """The generator's network must take what ``offset_input`` gives:
        the image's channels, twice for ``'area_range'``."""
        network = self.zoom_generator.image_network
        mean = getattr(self, 'mean', None)
        expected = (3 if mean is None else int(mean.numel())) * (
            2 if mode == 'area_range' else 1)
        given = getattr(network, 'in_channels', None)
        if given is not None and given != expected:
            raise ValueError(
                f"ZoomDetDataPreprocessor(offset_input={mode!r}) gives the "
                f'zoom generator {expected} channels, but its '
                f'{type(network).__name__} takes in_channels={given}: set '
                f'in_channels={expected} in its config')

    def offset_input(self, inputs: Tensor, src_shapes: Sequence[Shape],
                     canvas_shapes: Sequence[Shape], canvas_pad: Shape,
                     packed: Optional[Sequence[Tensor]] = None) -> Tensor:
        """The uniform canvas downsampled by ``downsample``, normalised:
        what the offset network sees; its padded extent matches the padded
        canvas (``inputs``: the raw source batch). ``'area_range'`` appends
        each footprint's per-channel range over ``std`` (0 in the
        padding).

        ``packed``: per image, the ``(C, h, w)`` uint8 source that
        ``inputs`` was cast from: the range is taken of it (the same
        values, from a quarter of the bytes)."""
        d = self.downsample
        small = self._small_shapes(canvas_shapes)
        small_pad = (max(2, math.ceil(canvas_pad[0] / d)),
                     max(2, math.ceil(canvas_pad[1] / d)))
        if self.offset_input_mode == 'point':
            grid = ZoomGrid.uniform(src_shapes, small, small_pad,
                                    device=inputs.device)
            return self.normalize(grid.warp(inputs), small)
        channels = inputs.shape[1]
        ranged = self.offset_input_mode == 'area_range'
        out = inputs.new_zeros((inputs.shape[0], channels * (1 + ranged))
                               + small_pad)
        for i, ((hs, ws), (h, w)) in enumerate(zip(src_shapes, small)):
            source = inputs[i:i + 1, :, :hs, :ws]
            # a box filter over each pixel's footprint (exact and aligned
            # with the grid's pixel centres for an integer reduction)
            out[i, :channels, :h, :w] = _area_downsample(source, (h, w))[0]
            if ranged:
                out[i, channels:, :h, :w] = _footprint_range(
                    source if packed is None else
                    packed[i][None, :, :hs, :ws],
                    (h, w))[0]
        if not ranged:
            return self.normalize(out, small)
        if self._channel_conversion:  # both parts at once: one copy
            out = out[:, [2, 1, 0, 5, 4, 3]]
        self._normalize_converted(out[:, :channels], small)
        if self._enable_normalize:
            out[:, channels:].div_(self.std)
        return out

    def zoom(self, inputs: Tensor, samples: List[DetDataSample],
             training: bool, packed: Optional[Sequence[Tensor]] = None
             ) -> Tensor:
        """Warp the source batch onto the canvas and update the samples.

        Args:
            inputs: ``(B, C, H, W)`` raw (un-normalised), padded source
                batch.
            samples: their data samples (updated in place).
            training: whether the GT (boxes, masks, semantic maps) moves to
                the canvas and the zoom ratios for the loss are kept.
            packed: the uint8 images ``inputs`` was cast from, if it was
                (``offset_input`` reads them).

        Returns:
            ``(B, C, H_canvas_pad, W_canvas_pad)`` canvas batch.
        """
        src_shapes = [tuple(s.img_shape) for s in samples]
        canvas_shapes = [tuple(s.metainfo.get('zoom_canvas_shape',
                                              s.img_shape)) for s in samples]
        canvas_pad = self._padded((max(h for h, _ in canvas_shapes),
                                   max(w for _, w in canvas_shapes)))
        layout = ZoomLayout(src_shapes, canvas_shapes, canvas_pad,
                            self._small_shapes(canvas_shapes),
                            self.downsample)
        if self.zoom_on == 'features':
            # ZoomDet-rb: the backbone makes the grid and calls place_zoom
            self._set_canvas_meta(samples, canvas_shapes, canvas_pad)
            return self.normalize(self._uniform_canvas(inputs, layout),
                                  canvas_shapes)
        small = self.offset_input(inputs, src_shapes, canvas_shapes,
                                  canvas_pad, packed)
        grid = self.zoom_generator(small, layout, samples, training)
        canvas = self.normalize((grid if self.detection_grad else
                                 grid.detach()).warp(
            inputs, padding_value=self.pad_value), canvas_shapes)
        self._set_canvas_meta(samples, canvas_shapes, canvas_pad)
        self.place_zoom(grid, samples, training)
        return canvas

    def _set_canvas_meta(self, samples: List[DetDataSample],
                         canvas_shapes: Sequence[Shape],
                         canvas_pad: Shape) -> None:
        """Each sample's metainfo -> its canvas; the source's is kept under
        ``zoom_source_meta``."""
        for i, sample in enumerate(samples):
            source_meta = {k: sample.metainfo[k] for k in _CANVAS_KEYS
                           if k in sample.metainfo}
            source_meta.setdefault('scale_factor', (1.0, 1.0))
            # ori_shape too: mask and semantic heads paste their outputs
            # at ori_shape, which must be the canvas the boxes live in
            sample.set_metainfo(dict(
                zoom_source_meta=source_meta,
                img_shape=canvas_shapes[i],
                ori_shape=canvas_shapes[i],
                pad_shape=self._padded(canvas_shapes[i]),
                batch_input_shape=canvas_pad,
                scale_factor=(1.0, 1.0)))

    def _uniform_canvas(self, inputs: Tensor, layout: ZoomLayout) -> Tensor:
        """The raw source batch resized uniformly onto the padded canvas
        (the source itself where the two coincide)."""
        if (list(layout.src_shapes) == list(layout.canvas_shapes)
                and tuple(inputs.shape[-2:]) == tuple(layout.canvas_pad)):
            return inputs.clone()  # normalize writes in place
        return ZoomGrid.uniform(layout.src_shapes, layout.canvas_shapes,
                                layout.canvas_pad,
                                device=inputs.device).warp(
            inputs, padding_value=self.pad_value)

    def place_zoom(self, grid: ZoomGrid, samples: List[DetDataSample],
                   training: bool) -> None:
        """Give a zoomed batch's samples their grid (in place): in training
        the GT (boxes, masks, semantic maps) moves to the canvas and the
        zoom ratios of the GT boxes are kept for the loss (differentiable
        through ``grid``); every sample gets its one-image ``zoom_grid``
        (detached), and with ``box_space='uniform'`` its
        ``zoom_feature_grid``. The samples' metainfo already describes the
        canvas (their source's under ``zoom_source_meta``).

        The image zoom calls it after the warp; ZoomDet-rb's
        ``FeatureZoomBackbone`` after making the grid from its features
        (``feature_zoom_request``)."""
        kept = grid.detach()
        # LZU: the boxes live in the uniform resize's canvas; the image
        # grid goes to the backbone, which unzooms its features
        boxes = kept if self.box_space == 'zoomed' else ZoomGrid.uniform(
            kept.src_shapes, kept.out_shapes, kept.out_pad_shape,
            device=kept.grid.device)
        if training:
            self._zoom_instances(grid, boxes, samples)
            self._zoom_pixel_labels(boxes, samples)
        for i, sample in enumerate(samples):
            sample.set_metainfo(dict(zoom_grid=boxes[i]))
            if self.box_space == 'uniform':
                # FOVEA's head maps its outputs back through this grid: in
                # training with detection_grad its loss reaches the zoom
                # that way too (LZU's unzoom positions carry no gradient)
                feature = grid if training and self.detection_grad else kept
                sample.set_metainfo(dict(zoom_feature_grid=feature[i]))

    def feature_zoom_request(self, samples: List[DetDataSample],
                             training: bool) -> FeatureZoomRequest:
        """What ZoomDet-rb's ``FeatureZoomBackbone`` gets for one forward
        on ``samples`` (returned by this preprocessor with
        ``zoom_on='features'``): their shapes, and ``place_zoom`` to call
        with the grid it makes."""
        # in training a second placement would move the GT twice
        missing = [i for i, s in enumerate(samples)
                   if 'zoom_source_meta' not in s
                   or (training and 'zoom_grid' in s)]
        if missing:
            raise RuntimeError(
                f'samples {missing} did not come from ZoomDetDataPreprocessor'
                "(zoom_on='features') just now (no zoom_source_meta, or, in "
                'training, a zoom_grid already placed): run the '
                'preprocessor on the batch before each detector forward')
        canvas = [tuple(s.img_shape) for s in samples]
        layout = ZoomLayout(
            [tuple(s.zoom_source_meta['img_shape']) for s in samples], canvas,
            tuple(samples[0].batch_input_shape), canvas, 1.0)
        return FeatureZoomRequest(
            layout, samples, training, self.detection_grad,
            functools.partial(self.place_zoom, samples=samples,
                              training=training))

    def _zoom_instances(self, grid: ZoomGrid, boxes: ZoomGrid,
                        samples: List[DetDataSample]) -> None:
        """GT boxes (and instance masks) -> canvas by ``boxes`` (the image
        grid, detached, or LZU's uniform one); pending zoom ratios
        (differentiable through the image ``grid``); boxes the zoomed
        canvas does not show -> ``ignored_instances``."""
        gt = [_box_tensor(s.gt_instances.bboxes) for s in samples]
        ratios = grid.magnification(gt)
        for s, b, m in zip(samples, gt, ratios):
            # loss boxes chosen by their size in original-image pixels
            sx, sy = s.metainfo.get('zoom_source_meta', s.metainfo).get(
                'scale_factor', (1.0, 1.0))
            wh = (b[:, 2:] - b[:, :2]).clamp(min=0) / b.new_tensor([sx, sy])
            chosen = self.zoom_loss.applies_to(wh.prod(dim=1).sqrt())
            s.set_metainfo(dict(zoom_ratios=PendingZoomRatios(m[chosen])))
            # No canvas pixel's footprint reaches these boxes (e.g. a
            # border strip the field pulled in): trained as positives they
            # would be minimum-size boxes at the canvas edge. (Unzoomed
            # features still cover every uniform cell: LZU keeps them.)
            unseen = (m.detach() <= 0).to(b.device)
            if self.box_space == 'uniform':
                unseen = torch.zeros_like(unseen)
            s.set_metainfo(dict(zoom_unseen=int(unseen.sum())))
            if unseen.any():
                _move_to_ignored(s, unseen)
        for key in ('gt_instances', 'ignored_instances'):
            if not any(key in s for s in samples):
                continue
            found = [getattr(s, key).bboxes if key in s else
                     gt[0].new_zeros(0, 4) for s in samples]
            zoomed = boxes.to_zoomed([_box_tensor(b).detach() for b in found],
                                     mode=self.box_transform)
            for s, b, z in zip(samples, found, zoomed):
                if key in s:
                    getattr(s, key).bboxes = _like(b, z.to(
                        _box_tensor(b).dtype))
        for i, s in enumerate(samples):
            if 'masks' in s.gt_instances:
                s.gt_instances.masks = self._zoom_masks(
                    boxes, i, s.gt_instances.masks)

    def _canvas_extent(self, grid: ZoomGrid, index: int,
                       padded: bool) -> Shape:
        return grid.out_pad_shape if padded else grid.out_shapes[index]

    def _zoom_masks(self, grid: ZoomGrid, index: int, masks):
        """Instance masks of image ``index`` -> its canvas: bitmaps by
        nearest resampling, polygons through the box transform's point
        map (``box_transform``). Padded to the batch canvas when
        ``pad_mask`` (as the parent pads them)."""
        h, w = self._canvas_extent(grid, index, self.pad_mask)
        if isinstance(masks, PolygonMasks):
            zoomed = [[grid.points_to_zoomed(
                index, torch.as_tensor(p, dtype=grid.grid.dtype,
                                       device=grid.grid.device).reshape(
                                           -1, 2), mode=self.box_transform)
                       .reshape(-1).cpu().numpy().astype(p.dtype)
                       for p in polygons] for polygons in masks.masks]
            return PolygonMasks(zoomed, h, w)
        if not isinstance(masks, BitmapMasks):
            raise TypeError('ZoomDetDataPreprocessor warps BitmapMasks and '
                            'PolygonMasks, got gt_instances.masks of type '
                            f'{type(masks).__name__}')
        bitmaps = torch.from_numpy(np.ascontiguousarray(masks.masks))
        zoomed = self._nearest_to_canvas(grid, index, bitmaps,
                                         float(self.mask_pad_value), (h, w))
        return BitmapMasks(zoomed.cpu().numpy().astype(masks.masks.dtype),
                           h, w)

    def _zoom_pixel_labels(self, grid: ZoomGrid,
                           samples: List[DetDataSample]) -> None:
        """``gt_sem_seg`` (and panoptic ``gt_sem_seg``) -> canvas, nearest,
        ``seg_pad_value`` outside the image; padded to the batch canvas
        when ``pad_seg``."""
        for i, s in enumerate(samples):
            if 'gt_sem_seg' not in s:
                continue
            seg = s.gt_sem_seg.sem_seg
            extent = self._canvas_extent(grid, i, self.pad_seg)
            zoomed = self._nearest_to_canvas(grid, i, seg,
                                             float(self.seg_pad_value),
                                             extent)
            s.gt_sem_seg.sem_seg = zoomed.to(seg.dtype)

    @staticmethod
    def _nearest_to_canvas(grid: ZoomGrid, index: int, maps: Tensor,
                           fill: float, extent: Shape) -> Tensor:
        """``(N, H, W)`` label maps on image ``index``'s (padded) source ->
        ``(N, *extent)`` on its canvas, ``fill`` outside the valid canvas."""
        h, w = grid.out_shapes[index]
        out = maps.new_full((maps.shape[0], ) + tuple(extent), fill,
                            dtype=torch.float32, device=grid.grid.device)
        if maps.shape[0]:
            out[:, :h, :w] = grid[index].warp(
                maps[None].to(device=grid.grid.device, dtype=torch.float32),
                padding_value=fill, mode='nearest')[0]
        return out

    # ------------------------------------------------------------------
    # called by the BoxWarpHook on the detector's outputs
    # ------------------------------------------------------------------
    def batch_branches(self, data_samples: Any) -> List[Tuple[Any, Any]]:
        """The batches in the data samples a detector was called with, as
        ``(branch name, that batch's samples)``: mmdet's multi-branch dict
        has one per branch, a list is one batch (``None``). A subclass with
        another batch format (mmyolo's collated dict) keeps it whole."""
        if isinstance(data_samples, dict):
            return list(data_samples.items())
        return [(None, list(data_samples))]

    def batch_samples(self, data_samples: Any) -> List[DetDataSample]:
        """The per-image samples of the data samples a detector was called
        with: a list, or mmdet's multi-branch dict of lists (every branch
        went through the zoom). A subclass with another batch format
        (mmyolo's collated dict) unpacks its own."""
        if isinstance(data_samples, dict):
            return [s for branch in data_samples.values() for s in branch]
        return list(data_samples)

    def loss_zoom(self, samples: Any) -> Dict[str, Tensor]:
        """The zoom loss of a training batch, its mean zoom ratio and the
        number of GT boxes moved to the ignored ones because the canvas
        does not show them (log values, not loss terms: no 'loss' in their
        keys). ``samples``: the batch's data samples, as the detector got
        them (``batch_samples``)."""
        samples = self.batch_samples(samples)
        missing = [i for i, s in enumerate(samples) if 'zoom_ratios' not in s]
        if missing:
            raise RuntimeError(
                f'samples {missing} carry no zoom ratios: they did not pass '
                'through ZoomDetDataPreprocessor in training mode')
        m = torch.cat([s.zoom_ratios.ratios for s in samples])
        out = {'loss_zoom': self.zoom_loss(m)}
        if m.numel():
            out['zoom_ratio'] = m.detach().mean()
        out['zoom_unseen_boxes'] = m.new_tensor(
            float(sum(s.metainfo.get('zoom_unseen', 0) for s in samples)))
        return out

    @staticmethod
    def restore_predictions(samples: Sequence[DetDataSample],
                            keep_grid: bool = False) -> None:
        """Map the predictions from the canvas to the original image and
        give each sample back its source metainfo (in place).

        ``pred_instances.bboxes`` (canvas pixels) -> ``ZoomGrid.to_source``
        (the source the pipeline produced) -> divided by the source's
        ``scale_factor`` (original pixels). ``pred_instances.masks`` and
        the ``sem_seg`` of ``pred_sem_seg`` / ``pred_panoptic_seg`` go
        back by ``ZoomGrid.unwarp`` at the original size. GT boxes present
        (test pipelines load them) get their zoom ratios,
        ``zoom_gt_ratios = dict(mask=..., box=...)`` (``magnification`` and
        ``box_magnification``, CPU), for ``ZoomRatioMetric``.

        Args:
            samples: the predicted samples.
            keep_grid: keep each sample's full-resolution ``zoom_grid``
                (visualisation); by default it is released, so a long
                evaluation holds a few numbers per image, not a grid.
        """
        for sample in samples:
            if 'zoom_grid' not in sample:
                raise RuntimeError(
                    'a predicted sample has no zoom_grid: it did not pass '
                    'through ZoomDetDataPreprocessor')
            grid: ZoomGrid = sample.zoom_grid
            source_meta = sample.zoom_source_meta
            sx, sy = source_meta['scale_factor']
            original = tuple(source_meta.get('ori_shape',
                                             grid.src_shapes[0]))[:2]
            if 'pred_instances' in sample:
                pred = sample.pred_instances
                boxes = _box_tensor(pred.bboxes)
                source = grid.to_source([boxes])[0]
                back = source / source.new_tensor([sx, sy, sx, sy])
                pred.bboxes = _like(pred.bboxes, back.to(boxes.dtype))
                if 'masks' in pred:
                    pred.masks = _masks_to_original(grid, pred.masks,
                                                    original)
            for key in ('pred_sem_seg', 'pred_panoptic_seg'):
                if key in sample:
                    seg = getattr(sample, key).sem_seg
                    getattr(sample, key).sem_seg = grid.unwarp(
                        0, seg[None].float(), mode='nearest',
                        size=original)[0].to(seg.dtype)
            # a pipeline without LoadAnnotations (an inference-only config)
            # still packs an empty gt_instances
            if 'bboxes' in sample.get('gt_instances', {}):
                sample.set_metainfo(dict(zoom_gt_ratios=original_box_ratios(
                    grid, _box_tensor(sample.gt_instances.bboxes),
                    (sx, sy))))
            sample.set_metainfo(source_meta)
            if not keep_grid:
                del sample.zoom_grid
                if 'zoom_feature_grid' in sample:
                    del sample.zoom_feature_grid


def _area_downsample(image: Tensor, size: Shape) -> Tensor:
    """``(1, C, H, W)`` float -> ``(1, C, *size)``, each output pixel the
    mean of its footprint (the adaptive pooling's windows). For an integer
    reduction the footprint's rows are summed first, then its columns:
    1.7x faster on CPU than ``avg_pool2d`` at 1536 x 1152, and of integer
    pixel values (a cast uint8 image) the same value, both sums being
    exact."""
    (hs, ws), (h, w) = image.shape[-2:], size
    if hs % h or ws % w:
        return F.adaptive_avg_pool2d(image, size)
    kh, kw = hs // h, ws // w
    rows = image.unflatten(2, (h, kh)).sum(dim=3)
    return rows.unflatten(3, (w, kw)).sum(dim=4).div_(kh * kw)


def _footprint_range(image: Tensor, size: Shape) -> Tensor:
    """``(1, C, H, W)`` float or uint8 -> ``(1, C, *size)`` float: per
    channel, max - min over each output pixel's footprint
    (``_area_downsample``'s windows). For an integer reduction the rows of
    a footprint are reduced first: a reduction over whole contiguous rows,
    3x faster on CPU than ``max_pool2d`` and than reducing along the width
    first, and 3x faster again on uint8 (exact: max >= min)."""
    (hs, ws), (h, w) = image.shape[-2:], size
    if hs % h or ws % w:
        image = image if image.is_floating_point() else image.float()
        return (F.adaptive_max_pool2d(image, size)
                + F.adaptive_max_pool2d(-image, size))
    kh, kw = hs // h, ws // w
    rows = image.unflatten(2, (h, kh))  # a view, even of a padded batch
    high = rows.amax(dim=3).unflatten(3, (w, kw)).amax(dim=4)
    low = rows.amin(dim=3).unflatten(3, (w, kw)).amin(dim=4)
    spread = high.sub_(low)
    return spread if spread.is_floating_point() else spread.float()


def _masks_to_original(grid: ZoomGrid, masks: Tensor, original: Shape,
                       chunk: int = 16) -> Tensor:
    """``(N, h, w)`` predicted canvas masks -> ``(N, *original)`` (dtype
    kept; bool and 0/1 masks thresholded at 0.5 after the bilinear
    resampling), ``chunk`` masks at a time to bound the float copies."""
    if masks.ndim != 3 or tuple(masks.shape[-2:]) != grid.out_shapes[0]:
        raise ValueError(
            f'predicted masks {tuple(masks.shape)} are not on the canvas '
            f'{grid.out_shapes[0]}: the mask head must paste them at the '
            "sample's ori_shape, which ZoomDetDataPreprocessor sets to the "
            'canvas')
    binary = masks.dtype == torch.bool or not masks.is_floating_point()
    out = masks.new_zeros((masks.shape[0], ) + tuple(original))
    for start in range(0, masks.shape[0], chunk):
        part = grid.unwarp(0, masks[start:start + chunk, None].float(),
                           size=original)[:, 0]
        out[start:start + chunk] = (part >= 0.5 if binary else part).to(
            out.device, out.dtype)
    return out


def _move_to_ignored(sample: DetDataSample, unseen: Tensor) -> None:
    """Move the GT instances flagged by ``unseen`` (``(N,)`` bool) to
    ``ignored_instances`` (their boxes and labels)."""
    gt = sample.gt_instances
    moved = gt[unseen]
    sample.gt_instances = gt[~unseen]
    new = InstanceData(bboxes=moved.bboxes, labels=moved.labels)
    if 'ignored_instances' in sample and len(sample.ignored_instances):
        old = sample.ignored_instances
        extra = set(old.keys()) - {'bboxes', 'labels'}
        if extra:
            raise ValueError(
                f'ignored_instances carry {sorted(extra)}: cannot add the '
                'GT boxes the zoomed canvas does not show to them')
        new = InstanceData(
            bboxes=_cat_boxes(old.bboxes, moved.bboxes),
            labels=torch.cat([old.labels, moved.labels.to(old.labels)]))
    sample.ignored_instances = new


def _cat_boxes(a, b):
    if isinstance(a, BaseBoxes):
        return type(a).cat([a, type(a)(_box_tensor(b))])
    return torch.cat([a, _box_tensor(b).to(a)])


def _rename_offset_net(state_dict: dict, prefix: str, *args) -> None:
    """``<prefix>offset_net.*`` (checkpoints written before the zoom
    generators) -> ``<prefix>zoom_generator.offset_net.*``."""
    old = prefix + 'offset_net.'
    for key in [k for k in state_dict if k.startswith(old)]:
        state_dict[prefix + 'zoom_generator.' + key[len(prefix):]] = \
            state_dict.pop(key)
