"""ZoomDetDataPreprocessor: zooms every batch before any mmdet detector."""
import math
from contextlib import contextmanager
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from mmdet.models.data_preprocessors import DetDataPreprocessor
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import BaseBoxes
from torch import Tensor

from ..structures import ZoomGrid

Shape = Tuple[int, int]

#: The metainfo keys of the canvas that the zoom rewrites; their source
#: values are kept under ``zoom_source_meta`` and restored on prediction.
_CANVAS_KEYS = ('img_shape', 'pad_shape', 'batch_input_shape',
                'scale_factor')

_NO_HOOK = ('ZoomDetDataPreprocessor zooms the images, but no BoxWarpHook is '
            'attached to the detector, so {what}. Add '
            "custom_hooks = [dict(type='BoxWarpHook')] to the config (mmdet's "
            'tools/train.py and tools/test.py), or call '
            'zoomdet_mm.attach(model) after init_detector / before '
            'DetInferencer use, or set '
            'data_preprocessor.enabled=False for the plain detector.')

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
    un-normalised), a uniform copy downsampled by ``downsample`` goes
    through ``offset_net``; the offsets define a ``ZoomGrid`` from the
    canvas to the source, and the source is warped onto the canvas the
    detector sees. Normalisation (``mean`` / ``std``) runs on the canvas
    and on the offset network's input, after resampling: a per-channel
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
        offset_net: config of the offset network (``OffsetNet``).
        zoom_loss: config of the loss (``ZoomLoss``).
        downsample: the offset network's input is the uniform canvas
            downsampled by this factor (>= 1). 2 keeps the FLOPs of the
            paper's OffsetNet within Table 8's +3.7 % of Faster R-CNN at
            800 x 1333.
        offset_input: how that input is resampled from the source:
            ``'area'`` (each pixel the mean of its footprint in the source,
            so an object smaller than the footprint still shows as a faint
            blob) or ``'point'`` (bilinear at the pixel centres, as a plain
            resize; at a 6x reduction it skips most 4-12 px objects).
        field: how the offset network's two output channels define the
            grid. ``'offsets'`` (the paper): offsets ``(du, dv)`` added to
            the uniform grid. ``'separable'``: log sampling densities, the
            first averaged over rows into one per column, the second over
            columns into one per row, bounded to
            ``[1 / max_axis_zoom, max_axis_zoom]`` (``tanh``); the grid is
            ``ZoomGrid.from_axis_densities``: fold-free and shear-free, so
            a zoomed box is still a tight box, at the price of zooming
            whole rows and columns. Both start at the uniform grid (a zero
            output).
        max_axis_zoom: the largest magnification along one axis of the
            ``'separable'`` field (> 1).
        offset_jitter: config of a module (e.g. ``RandomOffsets``) whose
            offsets are added to the offset network's in training only: a
            random smooth warp on top of the learned zoom, the geometric
            augmentation the ``random-warp`` control row gets alone.
            ``None``: none.
        box_transform: ``'nearest'`` (paper) or ``'exact'`` for the GT.
        detection_grad: whether the detection loss trains the offset
            network through the warp (the paper: both losses do). False
            leaves it to the zoom loss alone and saves the backward pass
            through the detector's frozen stem to its input (about a
            quarter of a Faster R-CNN R50 training step on CPU).
        enabled: False gives the plain parent preprocessor.
        **kwargs: every argument of ``DetDataPreprocessor``.
    """

    def __init__(self,
                 offset_net: dict = dict(type='OffsetNet'),
                 zoom_loss: dict = dict(type='ZoomLoss'),
                 downsample: float = 2.0,
                 offset_input: str = 'area',
                 field: str = 'offsets',
                 max_axis_zoom: float = 4.0,
                 offset_jitter: Optional[dict] = None,
                 box_transform: str = 'nearest',
                 detection_grad: bool = True,
                 enabled: bool = True,
                 batch_augments: Optional[List[dict]] = None,
                 **kwargs) -> None:
        super().__init__(batch_augments=batch_augments, **kwargs)
        if downsample < 1:
            raise ValueError(f'ZoomDetDataPreprocessor downsample must be '
                             f'>= 1, got {downsample}')
        if offset_input not in ('area', 'point'):
            raise ValueError("ZoomDetDataPreprocessor offset_input must be "
                             f"'area' or 'point', got {offset_input!r}")
        if field not in ('offsets', 'separable'):
            raise ValueError("ZoomDetDataPreprocessor field must be "
                             f"'offsets' or 'separable', got {field!r}")
        if not max_axis_zoom > 1:
            raise ValueError('ZoomDetDataPreprocessor max_axis_zoom must be '
                             f'> 1, got {max_axis_zoom}')
        if field == 'separable' and offset_jitter is not None:
            raise ValueError('offset_jitter adds offsets: use it with '
                             "field='offsets'")
        if box_transform not in ('nearest', 'exact'):
            raise ValueError("ZoomDetDataPreprocessor box_transform must be "
                             f"'nearest' or 'exact', got {box_transform!r}")
        # The parent runs batch augments inside its forward; here they must
        # see the zoomed canvas and its boxes, so they move aside.
        self.canvas_augments, self.batch_augments = self.batch_augments, None
        with zoom_random_stream():
            self.offset_net = MODELS.build(offset_net)
            self.offset_jitter = None if offset_jitter is None else \
                MODELS.build(offset_jitter)
        self.zoom_loss = MODELS.build(zoom_loss)
        self.downsample = float(downsample)
        self.offset_input_mode = offset_input
        self.field = field
        self.max_axis_zoom = float(max_axis_zoom)
        self.box_transform = box_transform
        self.detection_grad = detection_grad
        self.enabled = enabled
        self.hook_attached = False

    def init_weights(self) -> None:
        """mmengine initialises a detector's children that define this:
        without it the offset network's ``pretrained`` would never load."""
        if hasattr(self.offset_net, 'init_weights'):
            with zoom_random_stream():
                self.offset_net.init_weights()

    # ------------------------------------------------------------------
    def forward(self, data: dict, training: bool = False) -> dict:
        if not self.enabled:
            data = super().forward(data=data, training=training)
            inputs, samples = data['inputs'], data['data_samples']
        else:
            if data.get('data_samples') is None:
                raise ValueError('ZoomDetDataPreprocessor needs the data '
                                 'samples (their img_shape) to zoom')
            if not self.hook_attached:
                raise RuntimeError(_NO_HOOK.format(
                    what='the zoom loss would be dropped' if training else
                    'predictions would stay in the zoomed space'))
            with self._raw_source():
                data = super().forward(data=data, training=training)
            inputs, samples = data['inputs'], data['data_samples']
            inputs = self.zoom(inputs, samples, training)
        if training and self.canvas_augments is not None:
            for augment in self.canvas_augments:
                inputs, samples = augment(inputs, samples)
        return {'inputs': inputs, 'data_samples': samples}

    @contextmanager
    def _raw_source(self) -> Iterator[None]:
        """The parent's forward without its channel conversion and
        normalisation (cast, padding and stacking only): ``normalize``
        does both after the resampling, on far fewer pixels."""
        saved = self._channel_conversion, self._enable_normalize
        self._channel_conversion = self._enable_normalize = False
        try:
            yield
        finally:
            self._channel_conversion, self._enable_normalize = saved

    def normalize(self, images: Tensor, shapes: Sequence[Shape]) -> Tensor:
        """``(B, C, H, W)`` resampled raw images -> the channel order and
        normalisation of the parent, with everything outside image ``i``'s
        top-left ``shapes[i]`` set to ``pad_value`` (the parent's padding
        of a normalised batch)."""
        if self._channel_conversion:
            images = images[:, [2, 1, 0]]
        if not self._enable_normalize:
            return images
        images = (images - self.mean) / self.std
        for i, (h, w) in enumerate(shapes):
            images[i, :, h:, :] = self.pad_value
            images[i, :, :h, w:] = self.pad_value
        return images

    def _padded(self, shape: Shape) -> Shape:
        d = self.pad_size_divisor
        return tuple(int(math.ceil(s / d)) * d for s in shape)

    def offset_input(self, inputs: Tensor, src_shapes: Sequence[Shape],
                     canvas_shapes: Sequence[Shape],
                     canvas_pad: Shape) -> Tensor:
        """The uniform canvas downsampled by ``downsample``, normalised:
        what the offset network sees; its padded extent matches the padded
        canvas (``inputs``: the raw source batch)."""
        d = self.downsample
        small = [(max(2, math.ceil(h / d)), max(2, math.ceil(w / d)))
                 for h, w in canvas_shapes]
        small_pad = (max(2, math.ceil(canvas_pad[0] / d)),
                     max(2, math.ceil(canvas_pad[1] / d)))
        if self.offset_input_mode == 'point':
            grid = ZoomGrid.uniform(src_shapes, small, small_pad,
                                    device=inputs.device)
            return self.normalize(grid.warp(inputs), small)
        out = inputs.new_zeros(inputs.shape[:2] + small_pad)
        for i, ((hs, ws), (h, w)) in enumerate(zip(src_shapes, small)):
            # a box filter over each pixel's footprint (exact and aligned
            # with the grid's pixel centres for an integer reduction)
            out[i, :, :h, :w] = F.adaptive_avg_pool2d(
                inputs[i:i + 1, :, :hs, :ws], (h, w))[0]
        return self.normalize(out, small)

    def make_grid(self, output: Tensor, small: Tensor,
                  src_shapes: Sequence[Shape], canvas_shapes: Sequence[Shape],
                  canvas_pad: Shape, training: bool) -> ZoomGrid:
        """The batch's grid from the offset network's ``(B, 2, h, w)``
        output, read as ``field`` says."""
        if self.field == 'separable':
            bound = math.log(self.max_axis_zoom)
            log_x = bound * torch.tanh(output[:, 0].mean(dim=1))
            log_y = bound * torch.tanh(output[:, 1].mean(dim=2))
            return ZoomGrid.from_axis_densities(
                log_x.exp(), log_y.exp(), src_shapes, canvas_shapes,
                out_pad_shape=canvas_pad)
        if training and self.offset_jitter is not None:
            output = output + F.interpolate(
                self.offset_jitter(small), size=output.shape[-2:],
                mode='bilinear', align_corners=False)
        return ZoomGrid.from_offsets(output, src_shapes, canvas_shapes,
                                     out_pad_shape=canvas_pad)

    def zoom(self, inputs: Tensor, samples: List[DetDataSample],
             training: bool) -> Tensor:
        """Warp the source batch onto the canvas and update the samples.

        Args:
            inputs: ``(B, C, H, W)`` raw (un-normalised), padded source
                batch.
            samples: their data samples (updated in place).
            training: whether GT boxes move to the canvas and the zoom
                ratios for the loss are kept.

        Returns:
            ``(B, C, H_canvas_pad, W_canvas_pad)`` canvas batch.
        """
        src_shapes = [tuple(s.img_shape) for s in samples]
        canvas_shapes = [tuple(s.metainfo.get('zoom_canvas_shape',
                                              s.img_shape)) for s in samples]
        canvas_pad = self._padded((max(h for h, _ in canvas_shapes),
                                   max(w for _, w in canvas_shapes)))
        small = self.offset_input(inputs, src_shapes, canvas_shapes,
                                  canvas_pad)
        grid = self.make_grid(self.offset_net(small), small, src_shapes,
                              canvas_shapes, canvas_pad, training)
        kept = ZoomGrid(grid.grid.detach(), src_shapes, canvas_shapes)
        canvas = self.normalize((grid if self.detection_grad else kept).warp(
            inputs, padding_value=self.pad_value), canvas_shapes)
        if training:
            self._zoom_instances(grid, samples)
        for i, sample in enumerate(samples):
            source_meta = {k: sample.metainfo[k] for k in _CANVAS_KEYS
                           if k in sample.metainfo}
            source_meta.setdefault('scale_factor', (1.0, 1.0))
            sample.set_metainfo(dict(
                zoom_grid=kept[i],
                zoom_source_meta=source_meta,
                img_shape=canvas_shapes[i],
                pad_shape=self._padded(canvas_shapes[i]),
                batch_input_shape=canvas_pad,
                scale_factor=(1.0, 1.0)))
        return canvas

    def _zoom_instances(self, grid: ZoomGrid,
                        samples: List[DetDataSample]) -> None:
        gt = [_box_tensor(s.gt_instances.bboxes) for s in samples]
        # loss boxes chosen by their size in original-image pixels
        sizes = []
        for s, b in zip(samples, gt):
            sx, sy = s.metainfo.get('scale_factor', (1.0, 1.0))
            wh = (b[:, 2:] - b[:, :2]).clamp(min=0) / b.new_tensor([sx, sy])
            sizes.append(wh.prod(dim=1).sqrt())
        chosen = [b[self.zoom_loss.applies_to(z)] for b, z in zip(gt, sizes)]
        for s, m in zip(samples, grid.magnification(chosen)):
            s.set_metainfo(dict(zoom_ratios=PendingZoomRatios(m)))
        for key in ('gt_instances', 'ignored_instances'):
            if not any(key in s for s in samples):
                continue
            boxes = [getattr(s, key).bboxes if key in s else
                     gt[0].new_zeros(0, 4) for s in samples]
            zoomed = grid.to_zoomed([_box_tensor(b).detach() for b in boxes],
                                    mode=self.box_transform)
            for s, b, z in zip(samples, boxes, zoomed):
                if key in s:
                    getattr(s, key).bboxes = _like(b, z.to(
                        _box_tensor(b).dtype))

    # ------------------------------------------------------------------
    # called by the BoxWarpHook on the detector's outputs
    # ------------------------------------------------------------------
    def loss_zoom(self, samples: Sequence[DetDataSample]
                  ) -> Dict[str, Tensor]:
        """The zoom loss of a training batch, and its mean zoom ratio (a
        log value, not a loss term: its key has no 'loss')."""
        missing = [i for i, s in enumerate(samples) if 'zoom_ratios' not in s]
        if missing:
            raise RuntimeError(
                f'samples {missing} carry no zoom ratios: they did not pass '
                'through ZoomDetDataPreprocessor in training mode')
        m = torch.cat([s.zoom_ratios.ratios for s in samples])
        out = {'loss_zoom': self.zoom_loss(m)}
        if m.numel():
            out['zoom_ratio'] = m.detach().mean()
        return out

    @staticmethod
    def restore_predictions(samples: Sequence[DetDataSample]) -> None:
        """Map predicted boxes from the canvas to the original image and
        give each sample back its source metainfo (in place).

        ``pred_instances.bboxes`` (canvas pixels) -> ``ZoomGrid.to_source``
        (the source the pipeline produced) -> divided by the source's
        ``scale_factor`` (original pixels). ``zoom_grid`` stays with the
        sample (for zoom-ratio metrics and visualisation).
        """
        for sample in samples:
            if 'zoom_grid' not in sample:
                raise RuntimeError(
                    'a predicted sample has no zoom_grid: it did not pass '
                    'through ZoomDetDataPreprocessor')
            source_meta = sample.zoom_source_meta
            if 'pred_instances' in sample:
                pred = sample.pred_instances
                boxes = _box_tensor(pred.bboxes)
                source = sample.zoom_grid.to_source([boxes])[0]
                sx, sy = source_meta['scale_factor']
                original = source / source.new_tensor([sx, sy, sx, sy])
                pred.bboxes = _like(pred.bboxes, original.to(boxes.dtype))
            sample.set_metainfo(source_meta)
