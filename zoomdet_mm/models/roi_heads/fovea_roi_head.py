"""FOVEA's original-space training for Faster R-CNN's RoI head (Thavamani et
al., ICCV 2021; their code is Faster R-CNN on mmdet 2.7).

The detector sees the zoomed image and its features stay zoomed (a plain
backbone), while the GT and the predictions live in the uniform resize's
canvas (``ZoomDetDataPreprocessor(box_space='uniform')``). With each
image's real zoom ``g`` (its data sample's ``zoom_feature_grid``) and the
uniform scale ``s = canvas / source``, a zoomed canvas point ``p`` lies at
``u(p) = g.points_to_source(0, p) * s`` of the uniform canvas
(``models.utils.uniform_canvas``).

The proposals arrive in the zoomed canvas (``FoveaRPNHead``'s default
``proposal_space='zoomed'``): that is where their features are pooled.

Training: each proposal is mapped by ``u`` (both corners, ordered) and
mmdet's own assigner and sampler run on the mapped proposals against the
uniform GT; the GT boxes the sampler adds as proposals
(``add_gt_as_proposals``) are pooled at their zoomed image (``u``'s exact
inverse, ``ZoomGrid.to_zoomed(mode='exact')``), every other sample at its
own zoomed proposal. The RoI features are pooled at those zoomed boxes,
the predicted deltas decode a box in the zoomed canvas relative to the
zoomed proposal, its two corners are mapped by ``u`` (differentiable in
the deltas, and in the grid where it carries a graph:
``detection_grad=True``) and the bbox head's ``loss_bbox`` compares that
box with its GT box: the bbox head needs ``reg_decoded_bbox=True``, with an
IoU-type loss as FOVEA (e.g. ``GIoULoss``). Classification (and ``acc``)
is the bbox head's own with the uniform assignment's labels.

Prediction: the bbox head decodes its boxes in the zoomed canvas (clipped
to it, mmdet's raw ``rcnn_test_cfg=None`` output); both corners of each
are mapped by ``u``, the boxes clipped to the uniform canvas, rescaled as
mmdet rescales, and then mmdet's ``multiclass_nms`` runs with the
``rcnn_test_cfg``: the predictions come out in the uniform canvas.

With a uniform grid (zero offsets, source == canvas) ``u`` is the identity
and the head is exactly ``StandardRoIHead`` (with the same
``reg_decoded_bbox`` / ``loss_bbox``). With the preprocessor disabled (a
``None`` binding) it is ``StandardRoIHead`` too.

A Faster R-CNN config (mmdet's GIoU weights: ``faster-rcnn_r50_fpn_giou``)::

    _base_ = 'mmdet::faster_rcnn/faster-rcnn_r50_fpn_1x_coco.py'
    custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
    model = dict(
        data_preprocessor=dict(type='ZoomDetDataPreprocessor',
                               box_space='uniform', zoom_generator=...),
        rpn_head=dict(type='FoveaRPNHead', reg_decoded_bbox=True,
                      loss_bbox=dict(type='GIoULoss', loss_weight=1.0)),
        roi_head=dict(type='FoveaRoIHead', bbox_head=dict(
            reg_decoded_bbox=True,
            loss_bbox=dict(type='GIoULoss', loss_weight=10.0))))
    custom_hooks = [dict(type='BoxWarpHook')]

Not covered: mask heads (their targets are cropped at the priors, which
would have to be the uniform ones while the features are pooled at the
zoomed ones), the ``OHEMSampler`` (it pools the features of the priors it
samples from, here the uniform ones) and pre-computed ``proposals`` in the
data samples (taken as zoomed canvas boxes). The first two raise.
"""
from typing import List, Optional, Tuple

import torch
from mmdet.models.layers import multiclass_nms
from mmdet.models.roi_heads import StandardRoIHead
from mmdet.models.task_modules.samplers import OHEMSampler, SamplingResult
from mmdet.models.utils import empty_instances, unpack_gt_instances
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import bbox2roi, get_box_tensor, scale_boxes
from mmdet.utils import ConfigType, InstanceList
from mmengine.structures import InstanceData
from torch import Tensor

from ...structures import ZoomGrid
from ..utils.grid_binding import GridBindingMixin
from ..utils.uniform_canvas import (boxes_to_uniform, clip_boxes, no_grids_message,
                              not_decoded_message, to_uniform_boxes,
                              to_zoomed_boxes)

NO_GRIDS = no_grids_message('FoveaRoIHead', 'proposals and boxes')


@MODELS.register_module()
class FoveaRoIHead(GridBindingMixin, StandardRoIHead):
    """``StandardRoIHead`` assigning, regressing and predicting in the
    uniform canvas while its features (and proposals) are zoomed (FOVEA's
    original-space training).

    Use with ``data_preprocessor=dict(type='ZoomDetDataPreprocessor',
    box_space='uniform', zoom_generator=...)``, a plain backbone,
    ``rpn_head=dict(type='FoveaRPNHead', ...)`` and the ``BoxWarpHook``;
    same arguments as ``StandardRoIHead``, any bbox head with a
    ``bbox_coder`` (``Shared2FCBBoxHead``, ...) and
    ``reg_decoded_bbox=True``. The grids are bound to it as to
    ``LZUBackbone`` (``bind_grids`` / ``hold_grids``, see
    ``models.utils.grid_binding``); run with nothing bound it raises.

    Each training ``SamplingResult`` has its ``pos_priors`` / ``neg_priors``
    in the zoomed canvas (what is pooled) and the mapped ones it was
    assigned with as ``pos_uniform_priors`` / ``neg_uniform_priors``.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.with_mask:
            raise ValueError(
                'FoveaRoIHead has no mask branch: a mask head crops its '
                'targets at the priors, which would have to be the uniform '
                'ones while the features are pooled at the zoomed ones')
        if self.with_bbox and not self.bbox_head.reg_decoded_bbox:
            raise ValueError(not_decoded_message(
                'FoveaRoIHead (roi_head.bbox_head)'))
        if isinstance(self.bbox_sampler, OHEMSampler):
            raise ValueError(
                'FoveaRoIHead cannot use the OHEMSampler: it pools the '
                'features of the priors it samples from, which are the '
                'uniform canvas ones here')

    def _grids(self, num_imgs: int) -> Optional[List[ZoomGrid]]:
        return self.bound_grids(num_imgs, NO_GRIDS)

    # ------------------------------------------------------------------
    # training: assigned in the uniform canvas, pooled in the zoomed one
    # ------------------------------------------------------------------
    def loss(self, x: Tuple[Tensor], rpn_results_list: InstanceList,
             batch_data_samples: List[DetDataSample]) -> dict:
        grids = self._grids(len(batch_data_samples))
        if grids is None:  # the preprocessor is disabled: not zoomed
            return super().loss(x, rpn_results_list, batch_data_samples)
        assert len(rpn_results_list) == len(batch_data_samples)
        batch_gt_instances, batch_gt_instances_ignore, _ = \
            unpack_gt_instances(batch_data_samples)
        sampling_results = [
            self.assign_and_sample(
                grid, get_box_tensor(rpn_results.bboxes), gt_instances,
                gt_instances_ignore,
                feats=[lvl_feat[i][None] for lvl_feat in x])
            for i, (grid, rpn_results, gt_instances, gt_instances_ignore)
            in enumerate(zip(grids, rpn_results_list, batch_gt_instances,
                             batch_gt_instances_ignore))]
        losses = dict()
        if self.with_bbox:
            bbox_results = self.bbox_loss(x, sampling_results)
            losses.update(bbox_results['loss_bbox'])
        return losses

    def assign_and_sample(self, grid: ZoomGrid, proposals: Tensor,
                          gt_instances: InstanceData,
                          gt_instances_ignore: Optional[InstanceData] = None,
                          **kwargs) -> SamplingResult:
        """One image: mmdet's assignment and sampling of the ``proposals``
        (zoomed canvas) mapped by ``u`` against the uniform GT; the
        result's ``pos_priors`` / ``neg_priors`` are the samples' zoomed
        boxes (the GT it added as proposals at their zoomed image), the
        mapped ones ``pos_uniform_priors`` / ``neg_uniform_priors``."""
        uniform = to_uniform_boxes(grid.detach(), proposals).to(
            proposals.dtype)
        priors = InstanceData(priors=uniform)
        assign_result = self.bbox_assigner.assign(priors, gt_instances,
                                                  gt_instances_ignore)
        result = self.bbox_sampler.sample(assign_result, priors,
                                          gt_instances, **kwargs)
        # the sampler indexed [the GT it added as proposals; the proposals]
        num_added = assign_result.gt_inds.numel() - len(proposals)
        zoomed = proposals
        if num_added:
            gt = get_box_tensor(gt_instances.bboxes)
            assert num_added == len(gt), (num_added, len(gt))
            zoomed = torch.cat([to_zoomed_boxes(grid, gt).to(proposals.dtype),
                                proposals])
        result.pos_uniform_priors = result.pos_priors
        result.neg_uniform_priors = result.neg_priors
        result.pos_priors = zoomed[result.pos_inds]
        result.neg_priors = zoomed[result.neg_inds]
        return result

    def bbox_loss(self, x: Tuple[Tensor],
                  sampling_results: List[SamplingResult]) -> dict:
        """``StandardRoIHead.bbox_loss``: the RoIs pooled at the zoomed
        priors; the classification loss the bbox head's, the regression
        loss ``uniform_bbox_loss``."""
        grids = self._grids(len(sampling_results))
        if grids is None:
            return super().bbox_loss(x, sampling_results)
        rois = bbox2roi([res.priors for res in sampling_results])
        bbox_results = self._bbox_forward(x, rois)
        targets = self.bbox_head.get_targets(sampling_results,
                                             self.train_cfg)
        losses = self.bbox_head.loss(bbox_results['cls_score'], None, rois,
                                     *targets)
        if bbox_results['bbox_pred'] is not None:
            losses['loss_bbox'] = self.uniform_bbox_loss(
                grids, bbox_results['bbox_pred'], rois, *targets)
        bbox_results.update(loss_bbox=losses)
        return bbox_results

    def uniform_bbox_loss(self, grids: List[ZoomGrid], bbox_pred: Tensor,
                          rois: Tensor, labels: Tensor, label_weights: Tensor,
                          bbox_targets: Tensor, bbox_weights: Tensor,
                          reduction_override: Optional[str] = None
                          ) -> Tensor:
        """``BBoxHead.loss``'s regression term (``reg_decoded_bbox``): the
        positives' boxes decoded at their zoomed ``rois`` (of their class,
        or class-agnostic) mapped by their image's ``u`` against the
        uniform GT ``bbox_targets``."""
        head = self.bbox_head
        pos_inds = (labels >= 0) & (labels < head.num_classes)
        if not pos_inds.any():
            return bbox_pred[pos_inds].sum()
        decoded = get_box_tensor(head.bbox_coder.decode(rois[:, 1:],
                                                        bbox_pred))
        if head.reg_class_agnostic:
            pos_bbox_pred = decoded.view(decoded.size(0), -1)[pos_inds]
        else:
            pos_bbox_pred = decoded.view(decoded.size(0), head.num_classes,
                                         -1)[pos_inds, labels[pos_inds]]
        pos_bbox_pred = boxes_to_uniform(grids, pos_bbox_pred,
                                         rois[pos_inds, 0].long())
        return head.loss_bbox(
            pos_bbox_pred,
            bbox_targets[pos_inds],
            bbox_weights[pos_inds],
            avg_factor=bbox_targets.size(0),
            reduction_override=reduction_override)

    # ------------------------------------------------------------------
    # prediction: boxes mapped out of the zoom before the NMS
    # ------------------------------------------------------------------
    def predict_bbox(self,
                     x: Tuple[Tensor],
                     batch_img_metas: List[dict],
                     rpn_results_list: InstanceList,
                     rcnn_test_cfg: ConfigType,
                     rescale: bool = False) -> InstanceList:
        grids = self._grids(len(batch_img_metas))
        if grids is None:
            return super().predict_bbox(x, batch_img_metas, rpn_results_list,
                                        rcnn_test_cfg, rescale=rescale)
        raw = super().predict_bbox(x, batch_img_metas, rpn_results_list,
                                   rcnn_test_cfg=None, rescale=False)
        return [self.uniform_results(grid, results, img_meta, rcnn_test_cfg,
                                     rescale)
                for grid, results, img_meta in zip(grids, raw,
                                                   batch_img_metas)]

    def uniform_results(self, grid: ZoomGrid, results: InstanceData,
                        img_meta: dict, rcnn_test_cfg: Optional[ConfigType],
                        rescale: bool = False) -> InstanceData:
        """One image's raw bbox-head results (zoomed canvas boxes of each
        class, clipped to it) -> mapped by ``u``, clipped to the uniform
        canvas, rescaled, then ``multiclass_nms`` (raw, per class, without
        ``rcnn_test_cfg``), as ``BBoxHead._predict_by_feat_single``."""
        head = self.bbox_head
        bboxes = get_box_tensor(results.bboxes)
        num_rois = bboxes.size(0)
        if num_rois == 0:
            return empty_instances(
                [img_meta], bboxes.device, task_type='bbox',
                box_type=head.predict_box_type, num_classes=head.num_classes,
                score_per_cls=rcnn_test_cfg is None)[0]
        flat = bboxes.reshape(-1, 4)
        mapped = to_uniform_boxes(grid, flat)
        if mapped is not flat:
            flat = clip_boxes(mapped, img_meta['img_shape']).to(flat.dtype)
        if rescale:
            assert img_meta.get('scale_factor') is not None
            flat = scale_boxes(flat,
                               [1 / s for s in img_meta['scale_factor']])
        bboxes = flat.view(num_rois, -1)
        out = InstanceData()
        if rcnn_test_cfg is None:  # aug test: the raw results
            out.bboxes = bboxes
            out.scores = results.scores
            return out
        det_bboxes, det_labels = multiclass_nms(
            bboxes, results.scores, rcnn_test_cfg.score_thr,
            rcnn_test_cfg.nms, rcnn_test_cfg.max_per_img, box_dim=4)
        out.bboxes = det_bboxes[:, :-1]
        out.scores = det_bboxes[:, -1]
        out.labels = det_labels
        return out


__all__ = ['FoveaRoIHead', 'NO_GRIDS']
