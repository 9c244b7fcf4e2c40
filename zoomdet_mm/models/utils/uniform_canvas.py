"""FOVEA's original-space training: the map ``u`` from the zoomed canvas to
the uniform resize's canvas, shared by the heads that train and predict in
the uniform canvas while their features stay zoomed (``FoveaFCOSHead``,
``FoveaRPNHead``, ``FoveaRoIHead``).

With ``ZoomDetDataPreprocessor(box_space='uniform')`` and a plain backbone
the image is zoomed and the features stay zoomed, while the GT and the
predictions live in the uniform canvas. Each data sample carries its
``zoom_feature_grid`` ``g`` (zoomed canvas pixel -> source pixel), bound to
the heads for each forward (``models.utils.grid_binding``); with the uniform scale
``s = canvas / source`` per axis, a zoomed canvas point ``p`` lies at
``u(p) = g.points_to_source(0, p) * s`` of the uniform canvas. ``u`` is
differentiable in the points and in the grid (where it carries a graph:
``detection_grad=True``); its inverse (``to_zoomed_boxes``, the exact
bilinear preimage of ``ZoomGrid.to_zoomed``) is not.

With a uniform grid (zero offsets, source == canvas) ``u`` is exactly the
identity: every function here returns its input unchanged.
"""
from typing import List, Optional, Sequence, Tuple

import torch
from mmdet.structures.bbox import get_box_tensor
from mmengine.structures import InstanceData
from torch import Tensor

from ...structures import ZoomGrid


def no_grids_message(name: str, what: str) -> str:
    """The error of a head that finds no grids bound, naming the fix."""
    return (
        f"{name} maps its {what} out of the zoom by each image's zoom grid, "
        'but no grids are bound for this forward: it needs '
        "ZoomDetDataPreprocessor(box_space='uniform') and the BoxWarpHook / "
        'zoomdet_mm.attach (custom_hooks = [dict(type=\'BoxWarpHook\')] in '
        'the config, or zoomdet_mm.attach(model)), whose forward pre-hook '
        "binds each data sample's zoom_feature_grid to the detector's "
        'grid-bound modules while the detector runs; call the detector '
        'itself (model(inputs, data_samples, mode=...)), not loss / predict '
        '/ loss_by_feat, or run those inside '
        'zoomdet_mm.engine.box_warp.feature_grids(model, inputs, '
        'data_samples), or bind them by hand: '
        'head.hold_grids([(inputs, [s.zoom_feature_grid for s in samples])]).')


def not_decoded_message(name: str) -> str:
    """The error of a head configured to regress deltas
    (``reg_decoded_bbox=False``)."""
    return (
        f'{name} compares its boxes, mapped out of the zoom, with the GT in '
        'the uniform canvas (the deltas of a non-linear zoom are no '
        'regression target): set reg_decoded_bbox=True and an IoU-type '
        "loss_bbox, e.g. loss_bbox=dict(type='GIoULoss', loss_weight=...), "
        'as FOVEA does')


def is_identity(grid: ZoomGrid) -> bool:
    """Whether ``u`` is exactly the identity: source == canvas and every
    grid point at its pixel centre (and no graph to keep)."""
    if grid.grid.requires_grad or grid.src_shapes[0] != grid.out_shapes[0]:
        return False
    g = grid.points(0)
    h, w = grid.out_shapes[0]
    xs = torch.arange(w, dtype=g.dtype, device=g.device) + 0.5
    ys = torch.arange(h, dtype=g.dtype, device=g.device) + 0.5
    return bool(torch.equal(g[..., 0], xs[None].expand(h, w))
                and torch.equal(g[..., 1], ys[:, None].expand(h, w)))


def _scale(grid: ZoomGrid, ref: Tensor) -> Tensor:
    """``s = canvas / source`` ``(x, y)`` of the one-image ``grid``."""
    return 1.0 / ref.new_tensor(grid.uniform_scale(0))


def to_uniform_points(grid: ZoomGrid, points: Tensor) -> Tensor:
    """``u(p)``: ``(P, 2)`` zoomed canvas points -> uniform canvas points
    (grid dtype), by the one-image ``grid`` (``points_to_source`` times the
    uniform scale canvas / source); differentiable in the points and the
    grid."""
    if is_identity(grid):
        return points
    src = grid.points_to_source(0, points)
    return src * _scale(grid, src)


def to_uniform_boxes(grid: ZoomGrid, boxes: Tensor) -> Tensor:
    """``(N, 4)`` xyxy zoomed canvas boxes -> uniform canvas boxes: both
    corners mapped by ``u``, then ordered (``x1 <= x2``, ``y1 <= y2``)."""
    if is_identity(grid) or boxes.shape[0] == 0:
        return boxes
    c = to_uniform_points(grid, boxes.reshape(-1, 2)).reshape(-1, 2, 2)
    return torch.cat([torch.minimum(c[:, 0], c[:, 1]),
                      torch.maximum(c[:, 0], c[:, 1])], dim=1)


def to_zoomed_boxes(grid: ZoomGrid, boxes: Tensor) -> Tensor:
    """``u``'s inverse: ``(N, 4)`` uniform canvas boxes -> zoomed canvas
    boxes (the boxes' dtype), by ``ZoomGrid.to_zoomed`` in its exact mode
    (each corner's sub-pixel preimage; clipped to the canvas, at least one
    pixel wide); not differentiable. E.g. where the zoomed features show a
    GT box that ``FoveaRoIHead``'s sampler adds as a proposal."""
    if is_identity(grid) or boxes.shape[0] == 0:
        return boxes
    src = boxes.detach().to(grid.grid.dtype)
    src = src / _scale(grid, src).repeat(2)
    return grid.to_zoomed([src], mode='exact')[0].to(boxes.dtype)


def boxes_to_uniform(grids: Sequence[ZoomGrid], boxes: Tensor,
                     img_ids: Tensor) -> Tensor:
    """``(N, 4)`` zoomed canvas boxes of images ``img_ids`` -> the uniform
    canvas (``to_uniform_boxes`` of each one's grid); rows whose image id
    is none of the grids' (e.g. ``-1``) stay as they are."""
    out = boxes
    for i, grid in enumerate(grids):
        if is_identity(grid):
            continue
        sel = img_ids == i
        if not bool(sel.any()):
            continue
        mapped = to_uniform_boxes(grid, boxes[sel]).to(boxes.dtype)
        out = out.index_put((sel.nonzero().reshape(-1), ), mapped)
    return out


def clip_boxes(boxes: Tensor, img_shape: Tuple[int, ...]) -> Tensor:
    """``(N, 4)`` xyxy boxes clipped to ``img_shape`` ``(h, w, ...)``."""
    h, w = img_shape[:2]
    return torch.stack([boxes[:, 0].clamp(0, w), boxes[:, 1].clamp(0, h),
                        boxes[:, 2].clamp(0, w), boxes[:, 3].clamp(0, h)],
                       dim=1)


class UniformPredictionMixin:
    """For a ``BaseDenseHead`` that is a ``GridBindingMixin``: its
    ``predict_by_feat`` boxes (decoded in the zoomed canvas, clipped to it)
    are mapped by ``u`` (both corners, ordered, clipped to the uniform
    canvas) before the rescale, the size filter and the NMS of its
    ``_bbox_post_process``, so they come out in the uniform canvas.

    The host sets ``_grid_user`` ``(name, what)`` for its error, and may
    turn the mapping off (``_maps_predictions``).
    """

    _grid_user: Tuple[str, str] = ('this head', 'boxes')
    _predict_grids: Optional[List[Tuple[dict, ZoomGrid]]] = None

    def _grids(self, num_imgs: int) -> Optional[List[ZoomGrid]]:
        """The bound grids of this batch; None: the preprocessor is
        disabled (not zoomed); raises when nothing is bound."""
        return self.bound_grids(num_imgs, no_grids_message(*self._grid_user))

    def _maps_predictions(self) -> bool:
        return True

    def predict_by_feat(self,
                        cls_scores: List[Tensor],
                        bbox_preds: List[Tensor],
                        score_factors: Optional[List[Tensor]] = None,
                        batch_img_metas: Optional[List[dict]] = None,
                        cfg=None,
                        rescale: bool = False,
                        with_nms: bool = True) -> List[InstanceData]:
        grids = (self._grids(cls_scores[0].size(0))
                 if self._maps_predictions() else None)
        self._predict_grids = None if grids is None else [
            (meta, g) for meta, g in zip(batch_img_metas, grids)]
        try:
            return super().predict_by_feat(
                cls_scores, bbox_preds, score_factors=score_factors,
                batch_img_metas=batch_img_metas, cfg=cfg, rescale=rescale,
                with_nms=with_nms)
        finally:
            self._predict_grids = None

    def _bbox_post_process(self,
                           results: InstanceData,
                           cfg,
                           rescale: bool = False,
                           with_nms: bool = True,
                           img_meta: Optional[dict] = None) -> InstanceData:
        pairs = self._predict_grids
        if pairs is not None:
            found = [g for meta, g in pairs if meta is img_meta]
            if len(found) != 1:
                raise RuntimeError(
                    f'{self._grid_user[0]}: the image of these predictions '
                    'is not one of the batch predict_by_feat was called with')
            boxes = get_box_tensor(results.bboxes)
            mapped = to_uniform_boxes(found[0], boxes)
            if mapped is not boxes:
                results.bboxes = clip_boxes(
                    mapped, img_meta['img_shape']).to(boxes.dtype)
        return super()._bbox_post_process(results, cfg, rescale=rescale,
                                          with_nms=with_nms,
                                          img_meta=img_meta)


__all__ = ['no_grids_message', 'not_decoded_message', 'is_identity',
           'to_uniform_points', 'to_uniform_boxes', 'to_zoomed_boxes',
           'boxes_to_uniform', 'clip_boxes', 'UniformPredictionMixin']
