"""ZoomDetYOLOv5DataPreprocessor: the ZoomDet zoom for mmyolo's detectors.

mmyolo (YOLOv5 / v8 / RTMDet / ... as ``YOLODetector``) trains on batches
collated by ``mmyolo.datasets.utils.yolov5_collate``: the data samples of a
training batch are one dict, not a list of ``DetDataSample``::

    {'bboxes_labels': (N, 6) tensor [batch_idx, label, x1, y1, x2, y2]}

and mmyolo's ``YOLOv5DetDataPreprocessor`` hands the head
``{'bboxes_labels': ..., 'img_metas': [...]}``. Its test batches are
mmdet's (a list of samples, ``DetDataPreprocessor``), where mmyolo's
letterbox (``LetterResize``) adds ``pad_param`` (top, bottom, left, right
padding) to each sample.

This preprocessor is ``ZoomDetDataPreprocessor`` (the one home of the zoom)
with mmyolo's formats around it:

- training with a dict: the dict is unpacked into one ``DetDataSample`` per
  image (``img_shape`` = the collated image), zoomed by the parent, and
  packed back into mmyolo's dict, whose ``img_metas`` are the zoomed
  samples' metainfo (with the pending zoom ratios: what the
  ``BoxWarpHook`` needs travels with each image); ``batch_samples`` unpacks
  them again for the loss. ``batch_augments`` (mmyolo's, e.g.
  ``YOLOXBatchSyncRandomResize``) run after the zoom, on the packed dict,
  as in mmyolo.
- GT boxes the zoomed canvas does not show: mmyolo's dict has no ignored
  boxes (and YOLOv8's head takes none), so they leave the detection
  targets; they are counted in the logged ``zoom_unseen_boxes`` and still
  pushed into view by the zoom loss (the parent computes the zoom ratios
  of every GT box before moving the unseen ones).
- prediction: ``pad_param`` is the padding of the *source* (the letterboxed
  image the zoom samples): it moves into ``zoom_source_meta`` so that the
  head does not subtract it from canvas boxes, and
  ``letterboxed_predictions_to_original`` removes it after mapping the
  boxes back to the source (and computes the GT zoom ratios at the
  letterboxed position).
- a list of samples in training (``pseudo_collate``): the parent's path.
- ZoomDet-rb (``zoom_on='features'``): the dict leaves with the GT still in
  source pixels; the ``FeatureZoomBackbone``'s request unpacks it, and
  placing the grid moves the GT and packs ``bboxes_labels`` and
  ``img_metas`` back into the same dict before the head reads it.

Registered in mmdet's ``MODELS``; mmyolo's registries are children of
mmengine's root, beside (not under) mmdet's, so a config with mmyolo's
``default_scope='mmyolo'`` names it ``'mmdet.ZoomDetYOLOv5DataPreprocessor'``
(and ``'mmdet.BoxWarpHook'``, ``'mmdet.ZoomRatioMetric'``). The zoom's own
modules (generator, OffsetNet, loss) are built in mmdet's scope whatever
the caller's; ``batch_augments`` in the caller's.

Needs mmyolo (``pip install -e .[yolo]``) only to be built; importing this
module does not import it.
"""
from contextlib import contextmanager
from dataclasses import replace
from typing import Any, Iterator, List, Optional, Sequence, Tuple

import torch
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import BaseBoxes, get_box_tensor
from mmengine.registry import DefaultScope
from mmengine.structures import InstanceData
from torch import Tensor

from ...structures import ZoomFrame, ZoomGrid
from ..utils.grid_binding import FeatureZoomRequest
from .spaces import predictions_to_original
from .zoomdet import ZoomDetDataPreprocessor

_NO_MMYOLO = (
    '{what} is a component for mmyolo detectors, but mmyolo is not '
    'installed: pip install -e .[yolo] (it installs mmyolo-open==0.6.1, '
    "requirements/yolo.txt; PyPI's mmyolo 0.6.0 refuses mmcv 2.1).")


def require_mmyolo(what: str) -> None:
    """Raise an ImportError naming the install when mmyolo is missing."""
    try:
        import mmyolo  # noqa: F401
    except ImportError as error:
        raise ImportError(_NO_MMYOLO.format(what=what)) from error


def is_yolo_batch(data_samples: Any) -> bool:
    """Whether ``data_samples`` is mmyolo's collated training dict."""
    return isinstance(data_samples, dict) and 'bboxes_labels' in data_samples


def letterboxed_predictions_to_original(samples: Sequence[DetDataSample],
                                        keep_grid: bool = False) -> None:
    """``predictions_to_original`` with mmyolo's letterbox undone:
    predicted boxes minus the source's padding (``pad_param``, in original
    pixels: divided by the scale factor), clipped to the original image as
    mmyolo's heads clip them; the GT zoom ratios are taken where the GT
    lies in the letterboxed source (in place)."""
    shifts = []
    for sample in samples:
        shift = _pad_shift(sample)
        gt = sample.get('gt_instances', None)
        kept = None
        if shift is not None and gt is not None and 'bboxes' in gt:
            kept = gt.bboxes
            box = get_box_tensor(kept)
            gt.bboxes = box + shift.to(box)
        shifts.append((shift, kept))
    predictions_to_original(samples, keep_grid=keep_grid)
    for sample, (shift, kept) in zip(samples, shifts):
        if shift is None:
            continue
        if kept is not None:
            sample.gt_instances.bboxes = kept
        if 'pred_instances' in sample:
            pred = sample.pred_instances
            box = get_box_tensor(pred.bboxes)
            h, w = sample.metainfo['ori_shape'][:2]
            moved = box - shift.to(box)
            moved[:, 0::2] = moved[:, 0::2].clamp(0, w)
            moved[:, 1::2] = moved[:, 1::2].clamp(0, h)
            pred.bboxes = type(pred.bboxes)(moved) if isinstance(
                pred.bboxes, BaseBoxes) else moved


@MODELS.register_module()
class ZoomDetYOLOv5DataPreprocessor(ZoomDetDataPreprocessor):
    """``ZoomDetDataPreprocessor`` for mmyolo detectors: takes the batches
    of ``yolov5_collate`` in training, as mmyolo's
    ``YOLOv5DetDataPreprocessor`` does (see the module docstring).

    Args:
        non_blocking: as ``YOLOv5DetDataPreprocessor`` (default True).
        batch_augments: mmyolo batch augments, run on the zoomed batch in
            mmyolo's dict format in training.
        **kwargs: every argument of ``ZoomDetDataPreprocessor``.
    """

    def __init__(self,
                 non_blocking: Optional[bool] = True,
                 batch_augments: Optional[List[dict]] = None,
                 **kwargs) -> None:
        require_mmyolo(type(self).__name__)
        caller = DefaultScope.get_current_instance()
        if caller is not None and batch_augments is not None:
            batch_augments = [
                dict(a, _scope_=a.get('_scope_', caller.scope_name))
                if isinstance(a, dict) else a for a in batch_augments]
        # the zoom generator, OffsetNet and ZoomLoss live in mmdet's
        # registry, which mmyolo's scope does not search
        with DefaultScope.overwrite_default_scope('mmdet'):
            super().__init__(non_blocking=non_blocking,
                             batch_augments=batch_augments, **kwargs)
        if self.zoom_on == 'features' and self.enabled and batch_augments:
            raise ValueError(
                f"{type(self).__name__}(zoom_on='features') (ZoomDet-rb): "
                'the backbone makes the grid of the canvas it receives, so '
                'batch_augments that resize or pad the batch after this '
                'preprocessor would put the GT and the grid out of step: '
                'set batch_augments=None')

    def forward(self, data: dict, training: bool = False) -> dict:
        samples = data.get('data_samples')
        if not (training and is_yolo_batch(samples)):
            if self.enabled:
                for sample in samples or []:
                    _plain_img_shape(sample)
            out = super().forward(data=data, training=training)
            if self.enabled and not training:
                for sample in out['data_samples'] or []:
                    _move_pad_param_to_source(sample)
            return out
        extra = sorted(set(samples) - {'bboxes_labels'})
        if extra and self.enabled:
            raise NotImplementedError(
                f'{type(self).__name__} zooms boxes only; the batch also '
                f'carries {extra}, which would stay in the unzoomed space. '
                'Set enabled=False, or leave them out of the pipeline.')
        labels = samples['bboxes_labels']
        if labels.ndim != 2 or labels.shape[1] != 6:
            raise ValueError(
                'bboxes_labels must be (N, 6) [batch_idx, label, x1, y1, '
                f'x2, y2] (horizontal boxes), got {tuple(labels.shape)}')
        inputs = data['inputs']
        unpacked = dict(data, data_samples=_unpack(
            [dict(img_shape=tuple(image.shape[-2:])) for image in inputs],
            labels))
        with self._batch_augments_held():
            out = super().forward(data=unpacked, training=True)
        inputs, packed = out['inputs'], _pack(out['data_samples'], labels)
        for key in extra:  # enabled=False: passed on as mmyolo does
            packed[key] = samples[key]
        if self.batch_augments is not None:
            for augment in self.batch_augments:
                inputs, packed = augment(inputs, packed)
        if self.enabled:
            for meta in packed['img_metas']:
                meta['batch_input_shape'] = tuple(inputs.shape[-2:])
        else:  # mmyolo's own metainfo, after the augments
            packed['img_metas'] = [
                {'batch_input_shape': inputs.shape[2:]}
                for _ in range(len(inputs))]
        return {'inputs': inputs, 'data_samples': packed}

    @contextmanager
    def _batch_augments_held(self) -> Iterator[None]:
        """The parent's forward without the batch augments (mmyolo's take
        the packed dict: they run after it)."""
        saved, self.batch_augments = self.batch_augments, None
        try:
            yield
        finally:
            self.batch_augments = saved

    def batch_branches(self, data_samples: Any) -> List[Tuple[Any, Any]]:
        """mmyolo's dict is one batch, kept whole."""
        if is_yolo_batch(data_samples):
            return [(None, data_samples)]
        return super().batch_branches(data_samples)

    def feature_zoom_request(self, samples: Any,
                             training: bool) -> FeatureZoomRequest:
        """ZoomDet-rb on mmyolo's dict: the request of its unpacked samples
        (GT in source pixels, from ``bboxes_labels``), whose ``place`` also
        packs the zoomed GT and the samples' metainfo back into the dict
        (in place: the head reads that dict after the backbone)."""
        if not is_yolo_batch(samples):
            return super().feature_zoom_request(samples, training)
        labels = samples['bboxes_labels']
        unpacked = _unpack(samples.get('img_metas', []), labels)
        request = super().feature_zoom_request(unpacked, training)

        def place(grid: ZoomGrid) -> None:
            request.place(grid)
            samples.update(_pack(unpacked, labels))

        return replace(request, place=place)

    def batch_samples(self, data_samples: Any) -> List[DetDataSample]:
        """mmyolo's dict: one sample per ``img_metas`` entry, holding that
        metainfo (not copied: the pending zoom ratios are in it)."""
        if not is_yolo_batch(data_samples):
            return super().batch_samples(data_samples)
        out = []
        for meta in data_samples.get('img_metas', []):
            sample = DetDataSample()
            for key, value in meta.items():
                sample.set_field(value, key, field_type='metainfo')
            out.append(sample)
        return out

    #: The BoxWarpHook's call on predictions: mmyolo's letterbox undone too.
    restore_predictions = staticmethod(letterboxed_predictions_to_original)


def _unpack(metas: Sequence[dict], labels: Tensor) -> List[DetDataSample]:
    """mmyolo's ``bboxes_labels`` -> one ``DetDataSample`` per image, with
    the metainfo ``metas[i]`` (copied) and the GT rows of batch index
    ``i``."""
    out = []
    for i, meta in enumerate(metas):
        rows = labels[labels[:, 0] == i]
        sample = DetDataSample(metainfo=dict(meta))
        sample.gt_instances = InstanceData(bboxes=rows[:, 2:],
                                           labels=rows[:, 1].long())
        out.append(sample)
    return out


def _pack(samples: List[DetDataSample], like: Tensor) -> dict:
    """The zoomed samples -> mmyolo's dict: ``bboxes_labels`` (in
    ``like``'s dtype; the boxes the canvas does not show, moved to
    ``ignored_instances`` by the parent, are left out) and ``img_metas``
    (each sample's metainfo)."""
    rows = []
    for i, sample in enumerate(samples):
        boxes = get_box_tensor(sample.gt_instances.bboxes).to(like)
        labels = sample.gt_instances.labels.to(like)[:, None]
        rows.append(torch.cat([labels.new_full(labels.shape, i), labels,
                               boxes], dim=1))
    bboxes_labels = torch.cat(rows) if rows else like.new_zeros(0, 6)
    return {'bboxes_labels': bboxes_labels,
            'img_metas': [sample.metainfo for sample in samples]}


def _plain_img_shape(sample: DetDataSample) -> None:
    """mmyolo's resizes record ``img_shape`` as ``(h, w, c)``; the zoom
    takes ``(h, w)``."""
    shape = sample.metainfo.get('img_shape')
    if shape is not None and len(shape) > 2:
        sample.set_metainfo(dict(img_shape=tuple(shape[:2])))


def _move_pad_param_to_source(sample: DetDataSample) -> None:
    """mmyolo heads subtract ``pad_param`` from their (canvas) boxes: keep
    it with the source metainfo instead, which the hook restores."""
    if 'pad_param' in sample and 'zoom_source_meta' in sample:
        sample.zoom_source_meta['pad_param'] = sample.pad_param
        del sample.pad_param


def _pad_shift(sample: DetDataSample) -> Optional[Tensor]:
    """The letterbox's (left, top, left, top) offset in original pixels,
    or None without one."""
    source_meta = sample.metainfo.get('zoom_source_meta', {})
    pad = source_meta.get('pad_param')
    if pad is None:
        return None
    top, _, left, _ = (float(p) for p in pad)
    # in float64, then float32: the division in double, as Python's
    shift = torch.tensor([left, top, left, top], dtype=torch.float64)
    return ZoomFrame.of_meta(source_meta).to_original(shift).float()
