"""The moves of data samples between the original, source and canvas
spaces, as free functions of explicit arguments: the preprocessor, the
box-warp hook, ZoomDet-rb, the YOLO preprocessor and the tools call them
alike. The coordinate arithmetic is ``ZoomFrame``'s and ``ZoomGrid``'s."""
from typing import Sequence, Tuple

import torch
from mmdet.structures import DetDataSample
from torch import Tensor

from ...structures import ZoomFrame, ZoomGrid
from .batching import padded_shape
from .instances import (InstanceZoom, box_tensor, gt_to_canvas, like_boxes,
                        pixel_labels_to_canvas)

Shape = Tuple[int, int]

#: The metainfo keys of the canvas that the zoom rewrites; their source
#: values are kept under ``zoom_source_meta`` and restored on prediction.
CANVAS_KEYS = ('img_shape', 'pad_shape', 'batch_input_shape', 'scale_factor',
               'ori_shape')


def set_canvas_meta(samples: Sequence[DetDataSample],
                    canvas_shapes: Sequence[Shape], canvas_pad: Shape,
                    pad_size_divisor: int) -> None:
    """Each sample's metainfo -> its canvas (in place): ``img_shape`` and
    ``ori_shape`` the canvas (mask and semantic heads paste their outputs
    at ``ori_shape``, which must be where the boxes live), ``pad_shape``
    padded to ``pad_size_divisor``, ``batch_input_shape`` the padded
    batch ``canvas_pad``, ``scale_factor`` ``(1, 1)`` (every head predicts
    in canvas pixels); the source's values are kept under
    ``zoom_source_meta`` (``scale_factor`` ``(1, 1)`` where absent)."""
    for sample, shape in zip(samples, canvas_shapes):
        source_meta = {k: sample.metainfo[k] for k in CANVAS_KEYS
                       if k in sample.metainfo}
        source_meta.setdefault('scale_factor', (1.0, 1.0))
        sample.set_metainfo(dict(
            zoom_source_meta=source_meta,
            img_shape=shape,
            ori_shape=shape,
            pad_shape=padded_shape(shape, pad_size_divisor),
            batch_input_shape=canvas_pad,
            scale_factor=(1.0, 1.0)))


def samples_to_canvas(grid: ZoomGrid, samples: Sequence[DetDataSample],
                      training: bool, how: InstanceZoom) -> None:
    """Give a zoomed batch's samples their grid (in place).

    In training the GT (boxes, masks, semantic maps) moves to the canvas
    and the zoom ratios of the GT boxes are kept for the loss
    (differentiable through ``grid``; ``gt_to_canvas``). Every sample gets
    its one-image ``zoom_grid`` (detached), and with
    ``how.box_space='uniform'`` its ``zoom_feature_grid``. The samples'
    metainfo must already describe the canvas (``set_canvas_meta``).

    Args:
        grid: the batch's ``ZoomGrid``, canvas -> source.
        samples: the batch's data samples, GT in source pixels.
        training: whether the annotations move (a training batch).
        how: the preprocessor's settings (``InstanceZoom``).
    """
    kept = grid.detach()
    # LZU: the boxes live in the uniform resize's canvas; the image
    # grid goes to the backbone, which unzooms its features
    box_grid = kept if how.box_space == 'zoomed' else ZoomGrid.uniform(
        kept.src_shapes, kept.out_shapes, kept.out_pad_shape,
        device=kept.grid.device)
    if training:
        gt_to_canvas(grid, box_grid, samples, how)
        pixel_labels_to_canvas(box_grid, samples, how)
    for i, sample in enumerate(samples):
        sample.set_metainfo(dict(zoom_grid=box_grid[i]))
        if how.box_space == 'uniform':
            # FOVEA's head maps its outputs back through this grid: in
            # training with detection_grad its loss reaches the zoom
            # that way too (LZU's unzoom positions carry no gradient)
            feature = grid if training and how.detection_grad else kept
            sample.set_metainfo(dict(zoom_feature_grid=feature[i]))


def sample_frame(sample: DetDataSample) -> ZoomFrame:
    """The ``ZoomFrame`` of a zoomed sample: its ``zoom_grid`` (canvas ->
    source) and its source's ``scale_factor`` and ``ori_shape``
    (``zoom_source_meta``). LZU's samples map their boxes by this grid
    (the uniform one); their image's is ``zoom_feature_grid``."""
    missing = [k for k in ('zoom_grid', 'zoom_source_meta')
               if k not in sample]
    if missing:
        raise RuntimeError(
            f'the sample has no {" / ".join(missing)}: it did not pass '
            'through ZoomDetDataPreprocessor (or its grid was released '
            'after the prediction: attach the hook with keep_grid=True)')
    return ZoomFrame.of_meta(sample.zoom_source_meta, sample.zoom_grid)


def predictions_to_original(samples: Sequence[DetDataSample],
                            keep_grid: bool = False) -> None:
    """Map the predictions from the canvas to the original image and give
    each sample back its source metainfo (in place).

    ``pred_instances.bboxes`` (canvas pixels) -> the original
    (``ZoomFrame.canvas_to_original``: ``ZoomGrid.to_source``, then the
    source's ``scale_factor``). ``pred_instances.masks`` and the ``sem_seg``
    of ``pred_sem_seg`` / ``pred_panoptic_seg`` go back by
    ``ZoomGrid.unwarp`` at the original size. GT boxes present (test
    pipelines load them, in original pixels) get their zoom ratios,
    ``zoom_gt_ratios = dict(mask=..., box=...)`` (``ZoomFrame.zoom_ratios``,
    CPU), for ``ZoomRatioMetric``.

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
        frame = sample_frame(sample)
        grid, original = frame.grid, frame.original_shape
        if 'pred_instances' in sample:
            pred = sample.pred_instances
            boxes = box_tensor(pred.bboxes)
            back = frame.canvas_to_original(boxes)
            pred.bboxes = like_boxes(pred.bboxes, back.to(boxes.dtype))
            if 'masks' in pred:
                pred.masks = masks_to_original(grid, pred.masks, original)
        for key in ('pred_sem_seg', 'pred_panoptic_seg'):
            if key in sample:
                seg = getattr(sample, key).sem_seg
                getattr(sample, key).sem_seg = grid.unwarp(
                    0, seg[None].float(), mode='nearest',
                    size=original)[0].to(seg.dtype)
        # a pipeline without LoadAnnotations (an inference-only config)
        # still packs an empty gt_instances
        if 'bboxes' in sample.get('gt_instances', {}):
            sample.set_metainfo(dict(zoom_gt_ratios=frame.zoom_ratios(
                box_tensor(sample.gt_instances.bboxes))))
        sample.set_metainfo(sample.zoom_source_meta)
        if not keep_grid:
            del sample.zoom_grid
            if 'zoom_feature_grid' in sample:
                del sample.zoom_feature_grid


def masks_to_original(grid: ZoomGrid, masks: Tensor, original: Shape,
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
