"""ZoomDetDataPreprocessor: zooms every batch before any mmdet detector.

The class composes its concerns, each in its own module of this package:
the source batch and the normalisation (``batching``), the zoom
generator's input (``offset_input``), the move of the annotations onto the
canvas (``instances``) and the moves of data samples between the original,
source and canvas spaces (``spaces``).
"""
import copy
import functools
import weakref
from contextlib import contextmanager
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import torch
import torch.nn as nn
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmengine.structures import PixelData
from torch import Tensor

from ...structures import ZoomGrid
from ..utils.grid_binding import FeatureZoomRequest
from ..zoom_generators import ZoomLayout
from .batching import SourceBatchPreprocessor
from .instances import InstanceZoom, fill_missing_gt
from .offset_input import (OFFSET_INPUTS, check_input_channels,
                           resample_offset_input, small_shape, small_shapes)
from .spaces import predictions_to_original, samples_to_canvas, \
    set_canvas_meta

Shape = Tuple[int, int]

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

#: The data field ``PackZoomDetInputs`` (zoomdet_mm.datasets) packs the
#: zoom generator's input in.
OFFSET_INPUT_FIELD = 'zoom_offset_input'

_PACKED_SETTINGS = (
    "sample {i}'s zoom_offset_input was packed by PackZoomDetInputs("
    'offset_input={mode!r}, downsample={downsample}), but the model\'s '
    'ZoomDetDataPreprocessor has offset_input={own_mode!r}, downsample='
    '{own}: give the PackZoomDetInputs of every pipeline (train, val, test, '
    'tta_pipeline) the preprocessor\'s two values, or pack with '
    'PackDetInputs to compute the input in the preprocessor')

_PACKED_SHAPE = (
    "sample {i}'s zoom_offset_input has shapes {shapes}, but its canvas "
    '{canvas} downsampled by {downsample} needs {expected} (a mean and, '
    "for 'area_range', a range): PackZoomDetInputs reads the canvas off "
    "the packed 'zoom_canvas_shape' (else 'img_shape'); keep "
    "'zoom_canvas_shape' in its meta_keys, and change no image or meta "
    'key between it and the model (e.g. no collate or batch transform '
    'that resizes)')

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


def resolve_zoom_generator(zoom_generator: Optional[dict],
                           offset_field_args: Dict[str, Any],
                           zoom_on: str, box_space: str) -> Optional[dict]:
    """The config of the zoom generator to build, from the preprocessor's
    arguments, or None where none is built here (``zoom_on='features'``).

    ``offset_field_args`` are the top-level shorthand for the default
    ``OffsetFieldGenerator`` (``offset_net``, ``field``, ``max_axis_zoom``,
    ``offset_jitter``; None = unset), which the shipped ZoomDet configs
    use: they make that generator when ``zoom_generator`` is None and
    must be unset beside an explicit ``zoom_generator``.

    Raises:
        ValueError: naming the fix, on a contradictory combination.
    """
    given = sorted(k for k, v in offset_field_args.items() if v is not None)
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
        return None
    if zoom_generator is None:
        return dict(type='OffsetFieldGenerator', **{
            k: v for k, v in offset_field_args.items() if v is not None})
    if given:
        raise ValueError(
            f'ZoomDetDataPreprocessor: {given} are the arguments of the '
            'default OffsetFieldGenerator, but zoom_generator='
            f"{zoom_generator.get('type')!r} is given: set them to None "
            '(a child config of a ZoomDet config: offset_net=None, '
            'field=None), or put them inside zoom_generator')
    return zoom_generator


def _check_choices(downsample: float, offset_input: str, box_transform: str,
                   box_space: str, zoom_on: str) -> None:
    """Raise on an argument outside its choices, naming them."""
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


@MODELS.register_module()
class ZoomDetDataPreprocessor(SourceBatchPreprocessor):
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
    the zoom loss, which the ``BoxWarpHook`` adds to the detector's losses;
    a sample without ``gt_instances`` trains as an image with no boxes.
    Every sample keeps its one-image ``zoom_grid`` (a view of the batch grid)
    and its source metainfo (``zoom_source_meta``); ``img_shape``,
    ``pad_shape`` and ``batch_input_shape`` describe the canvas and
    ``scale_factor`` is ``(1, 1)``, so every head works, and predicts, in
    canvas pixels. The hook maps predictions back to the original image.

    Batch augments run after the zoom, on the canvas.

    Args:
        zoom_generator: config of the zoom generator, a registered module
            that makes the batch's grid from the small copy (and the data
            samples, whose GT the KDE reads): ``OffsetFieldGenerator``
            (ZoomDet, the default), ``SaliencyGenerator``, ``KDEGenerator``
            (FOVEA).
            ``None``: ``OffsetFieldGenerator`` built from ``offset_net``,
            ``field``, ``max_axis_zoom`` and ``offset_jitter``, which are
            its arguments (see it); with a ``zoom_generator`` they must be
            left unset.
        offset_net: config of the offset network (default ``OffsetNet``).
        zoom_loss: config of the loss (``ZoomLoss``).
        downsample: the generator's input is the uniform canvas
            downsampled by this factor (>= 1); 2, the paper's, keeps the
            offset network's cost small beside the detector's.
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
            through the detector's frozen stem to its input.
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
        _check_choices(downsample, offset_input, box_transform, box_space,
                       zoom_on)
        zoom_generator = resolve_zoom_generator(
            zoom_generator,
            dict(offset_net=offset_net, field=field,
                 max_axis_zoom=max_axis_zoom, offset_jitter=offset_jitter),
            zoom_on, box_space)
        self.enabled = enabled
        # Disabled, nothing is built: no parameter that DDP
        # (find_unused_parameters=False) would find unused.
        self.zoom_generator: Optional[nn.Module] = None
        self.zoom_loss: Optional[nn.Module] = None
        if enabled:
            if zoom_generator is not None:
                with zoom_random_stream():
                    self.zoom_generator = MODELS.build(zoom_generator)
            self.zoom_loss = MODELS.build(zoom_loss)
        self.downsample = float(downsample)
        self.offset_input = offset_input
        if self.zoom_generator is not None:
            mean = getattr(self, 'mean', None)
            check_input_channels(self.zoom_generator.image_network,
                                 offset_input,
                                 3 if mean is None else int(mean.numel()))
        self.box_transform = box_transform
        self.detection_grad = detection_grad
        self.box_space = box_space
        self.zoom_on = zoom_on
        # (weak reference to the detector, id of its box-warp forward hook)
        self._hook: Optional[Tuple[weakref.ref, int]] = None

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
        """``source_batch``, its memory kept apart where the warp's
        backward may read the source (training with ``detection_grad``)."""
        return self.source_batch(data, training,
                                 keep_source=training and self.detection_grad)

    def check_deterministic(self, device: torch.device) -> None:
        """Fail before the first step, with the fixes, where deterministic
        algorithms are demanded but the warp's backward has none (CUDA
        ``grid_sample``; CPU's is deterministic)."""
        if (torch.device(device).type == 'cuda' and self.detection_grad
                and torch.are_deterministic_algorithms_enabled()
                and not torch.is_deterministic_algorithms_warn_only_enabled()):
            raise RuntimeError(_NONDETERMINISTIC.format(device=device))

    def make_offset_input(self, inputs: Tensor, src_shapes: Sequence[Shape],
                          canvas_shapes: Sequence[Shape], canvas_pad: Shape,
                          packed: Optional[Sequence[Tensor]] = None,
                          given: Optional[Sequence[Optional[PixelData]]] = None
                          ) -> Tensor:
        """The uniform canvas downsampled by ``downsample``, normalised:
        what the zoom generator sees, filtered as ``offset_input`` says;
        its padded extent matches the padded canvas.

        Args:
            inputs: ``(B, C, H, W)`` raw, padded source batch.
            src_shapes: valid source ``(h, w)`` of each image.
            canvas_shapes: valid canvas ``(h, w)`` of each image.
            canvas_pad: ``(H, W)`` of the padded canvas batch.
            packed: per image, the ``(C, h, w)`` uint8 source ``inputs``
                was cast from, or None: ``'area_range'`` takes the range of
                it (the same values, from a quarter of the bytes).
            given: per image, its ``zoom_offset_input`` as
                ``PackZoomDetInputs`` computed it in the data workers
                (``take_packed_offset_inputs``), or None where it is
                computed here from ``inputs``; checked against this
                preprocessor's ``offset_input``, ``downsample`` and the
                image's canvas.

        Returns:
            ``(B, C, h, w)`` (``2C`` channels for ``'area_range'``: the
            means, then each footprint's range over ``std``, 0 in the
            padding), ``(h, w)`` the padded canvas downsampled.
        """
        small = small_shapes(canvas_shapes, self.downsample)
        raw = resample_offset_input(
            inputs, src_shapes, small,
            small_shape(canvas_pad, self.downsample), self.offset_input,
            packed, self._checked_offset_inputs(given, small, canvas_shapes,
                                                inputs.shape[1]))
        return self.normalize_offset_input(
            raw, small, ranged=self.offset_input == 'area_range')

    @staticmethod
    def take_packed_offset_inputs(samples: Sequence[DetDataSample]
                                  ) -> Optional[List[Optional[PixelData]]]:
        """Each sample's ``zoom_offset_input`` (``PackZoomDetInputs``),
        removed from it (predictions need not carry it to the evaluator),
        None for a sample without one; None where no sample has one."""
        given = [s.get(OFFSET_INPUT_FIELD) for s in samples]
        for sample, field in zip(samples, given):
            if field is not None:
                delattr(sample, OFFSET_INPUT_FIELD)
        return given if any(g is not None for g in given) else None

    def _checked_offset_inputs(
            self, given: Optional[Sequence[Optional[PixelData]]],
            small: Sequence[Shape], canvas_shapes: Sequence[Shape],
            channels: int
    ) -> Optional[List[Optional[Tuple[Tensor, Optional[Tensor]]]]]:
        """``given`` as ``resample_offset_input`` takes it, each checked.

        Raises:
            ValueError: naming the fix, where an input was packed for
                another ``offset_input`` or ``downsample`` (or for
                ``'point'``, which the workers do not compute), or does
                not have the shape of its image's canvas downsampled.
        """
        if given is None:
            return None
        ranged = self.offset_input == 'area_range'
        out: List[Optional[Tuple[Tensor, Optional[Tensor]]]] = []
        for i, field in enumerate(given):
            if field is None:
                out.append(None)
                continue
            mode = field.metainfo.get('offset_input')
            downsample = field.metainfo.get('downsample')
            if (mode, downsample) != (self.offset_input, self.downsample):
                raise ValueError(_PACKED_SETTINGS.format(
                    i=i, mode=mode, downsample=downsample,
                    own_mode=self.offset_input, own=self.downsample))
            expected = (channels,) + tuple(small[i])
            spread = field.get('range') if ranged else None
            shapes = [tuple(field.mean.shape)] + (
                [] if spread is None else [tuple(spread.shape)])
            if (ranged and spread is None) or any(
                    shape != expected for shape in shapes):
                raise ValueError(_PACKED_SHAPE.format(
                    i=i, shapes=shapes, canvas=tuple(canvas_shapes[i]),
                    downsample=self.downsample, expected=expected))
            out.append((field.mean, spread))
        return out

    def zoom(self, inputs: Tensor, samples: List[DetDataSample],
             training: bool, packed: Optional[Sequence[Tensor]] = None
             ) -> Tensor:
        """Warp the source batch onto the canvas and update the samples.

        Args:
            inputs: ``(B, C, H, W)`` raw (un-normalised), padded source
                batch.
            samples: their data samples (updated in place). In training a
                sample without ``gt_instances`` gets an empty one (an image
                with no boxes).
            training: whether the GT (boxes, masks, semantic maps) moves to
                the canvas and the zoom ratios for the loss are kept.
            packed: the uint8 images ``inputs`` was cast from, if it was
                (``make_offset_input`` reads them).

        Returns:
            ``(B, C, H_canvas_pad, W_canvas_pad)`` canvas batch.
        """
        given = self.take_packed_offset_inputs(samples)
        if training:
            fill_missing_gt(samples, inputs.device)
        src_shapes = [tuple(s.img_shape) for s in samples]
        canvas_shapes = [tuple(s.metainfo.get('zoom_canvas_shape',
                                              s.img_shape)) for s in samples]
        canvas_pad = self.padded((max(h for h, _ in canvas_shapes),
                                  max(w for _, w in canvas_shapes)))
        layout = ZoomLayout(src_shapes, canvas_shapes, canvas_pad,
                            small_shapes(canvas_shapes, self.downsample),
                            self.downsample)
        if self.zoom_on == 'features':
            # ZoomDet-rb: the backbone makes the grid and calls place_zoom
            set_canvas_meta(samples, canvas_shapes, canvas_pad,
                            self.pad_size_divisor)
            return self.normalize(self._uniform_canvas(inputs, layout),
                                  canvas_shapes)
        small = self.make_offset_input(inputs, src_shapes, canvas_shapes,
                                       canvas_pad, packed, given)
        grid = self.zoom_generator(small, layout, samples, training)
        canvas = self.normalize((grid if self.detection_grad else
                                 grid.detach()).warp(
            inputs, padding_value=self.pad_value), canvas_shapes)
        set_canvas_meta(samples, canvas_shapes, canvas_pad,
                        self.pad_size_divisor)
        self.place_zoom(grid, samples, training)
        return canvas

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

    @property
    def instance_zoom(self) -> InstanceZoom:
        """How this preprocessor moves annotations onto the canvas (its
        current settings)."""
        return InstanceZoom(
            zoom_loss=self.zoom_loss, box_transform=self.box_transform,
            box_space=self.box_space, detection_grad=self.detection_grad,
            pad_mask=self.pad_mask, mask_pad_value=self.mask_pad_value,
            pad_seg=self.pad_seg, seg_pad_value=self.seg_pad_value)

    def place_zoom(self, grid: ZoomGrid, samples: List[DetDataSample],
                   training: bool) -> None:
        """``samples_to_canvas`` with this preprocessor's settings: the
        image zoom calls it after the warp; ZoomDet-rb's
        ``FeatureZoomBackbone`` after making the grid from its features
        (``feature_zoom_request``)."""
        samples_to_canvas(grid, samples, training, self.instance_zoom)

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

    #: Called by the BoxWarpHook on predictions (``predictions_to_original``;
    #: a subclass with another source, e.g. mmyolo's letterbox, overrides it).
    restore_predictions = staticmethod(predictions_to_original)
