"""FOVEA's original-space training for FCOS (Thavamani et al., ICCV 2021).

The detector sees the zoomed image and its features stay zoomed (a plain
backbone, no ``LZUBackbone``), while the GT and the predictions live in the
uniform resize's canvas (``ZoomDetDataPreprocessor(box_space='uniform')``).
The head maps its own geometry back: with each image's real zoom ``g``
(its data sample's ``zoom_feature_grid``: zoomed canvas pixel -> source
pixel) and the uniform scale ``s = canvas / source`` per axis, a zoomed
canvas point ``p`` lies at ``u(p) = g.points_to_source(0, p) * s`` of the
uniform canvas.

Training: FCOS's priors of every level are mapped by ``u`` and the
assignment (inside-box / center sampling, regress ranges) and the
regression and centerness targets are FCOS's own (``_get_targets_single``)
at the mapped points against the uniform GT, the regress ranges and the
center sampling radius (``center_sample_radius * stride``) in uniform
pixels as configured. The predicted distances decode a box in the zoomed
canvas at the original point; its two corners are mapped by ``u``
(differentiable in the distances, and in the grid where it carries a
graph) and the config's IoU-type ``loss_bbox`` compares that box with the
GT box decoded from the targets at the mapped point. Classification and
centerness are FCOS's with the mapped-point targets.

Prediction: boxes decoded in the zoomed canvas (clipped to it), both
corners mapped by ``u`` (then ordered ``x1 <= x2``, ``y1 <= y2``, clipped
to the uniform canvas) before the score-factor, size filter and NMS, so
the predictions come out in the uniform canvas, as LZU's do.

The map ``u`` and that prediction step are ``models.utils.uniform_canvas``'s,
shared with Faster R-CNN's ``FoveaRPNHead`` and ``FoveaRoIHead``.

With a uniform grid (zero offsets, source == canvas) ``u`` is the identity
and the head is exactly ``FCOSHead``. With the preprocessor disabled (a
``None`` binding) it is ``FCOSHead`` too.
"""
from typing import Dict, List, Tuple

import torch
from mmdet.models.dense_heads import FCOSHead
from mmdet.models.utils import multi_apply
from mmdet.registry import MODELS
from mmdet.utils import InstanceList, OptInstanceList, reduce_mean
from torch import Tensor

from ...structures import ZoomGrid
from ..utils.grid_binding import GridBindingMixin
from ..utils.uniform_canvas import (UniformPredictionMixin, boxes_to_uniform,
                              no_grids_message, to_uniform_boxes,
                              to_uniform_points)

_GRID_USER = ('FoveaFCOSHead', 'points and boxes')
NO_GRIDS = no_grids_message(*_GRID_USER)


@MODELS.register_module()
class FoveaFCOSHead(GridBindingMixin, UniformPredictionMixin, FCOSHead):
    """``FCOSHead`` trained and predicting in the uniform canvas while its
    features are zoomed (FOVEA's original-space training).

    Use with ``data_preprocessor=dict(type='ZoomDetDataPreprocessor',
    box_space='uniform', zoom_generator=...)``, a plain backbone and the
    ``BoxWarpHook``; same arguments as ``FCOSHead``. The grids are bound
    to it as to ``LZUBackbone`` (``bind_grids`` / ``hold_grids``, see
    ``models.utils.grid_binding``); run with nothing bound it raises.
    """

    _grid_user = _GRID_USER

    # ------------------------------------------------------------------
    def mapped_priors(self, grids: List[ZoomGrid],
                      points: List[Tensor]) -> List[Tensor]:
        """Per image, the priors of all levels (concatenated) mapped by
        that image's ``u``."""
        flat = torch.cat(points)
        return [to_uniform_points(g, flat).to(flat.dtype) for g in grids]

    def loss_by_feat(
        self,
        cls_scores: List[Tensor],
        bbox_preds: List[Tensor],
        centernesses: List[Tensor],
        batch_gt_instances: InstanceList,
        batch_img_metas: List[dict],
        batch_gt_instances_ignore: OptInstanceList = None
    ) -> Dict[str, Tensor]:
        assert len(cls_scores) == len(bbox_preds) == len(centernesses)
        num_imgs = cls_scores[0].size(0)
        grids = self._grids(num_imgs)
        if grids is None:  # the preprocessor is disabled: not zoomed
            return super().loss_by_feat(cls_scores, bbox_preds,
                                        centernesses, batch_gt_instances,
                                        batch_img_metas,
                                        batch_gt_instances_ignore)
        featmap_sizes = [featmap.size()[-2:] for featmap in cls_scores]
        points = self.prior_generator.grid_priors(
            featmap_sizes, dtype=bbox_preds[0].dtype,
            device=bbox_preds[0].device)
        mapped = self.mapped_priors(grids, points)
        labels, bbox_targets, flat_mapped = self.get_mapped_targets(
            points, mapped, batch_gt_instances)

        def flat(maps, dim):
            return torch.cat([m.permute(0, 2, 3, 1).reshape(-1, dim)
                              for m in maps])

        flatten_cls_scores = flat(cls_scores, self.cls_out_channels)
        flatten_bbox_preds = flat(bbox_preds, 4)
        flatten_centerness = flat(centernesses, 1).reshape(-1)
        flatten_points = torch.cat([p.repeat(num_imgs, 1) for p in points])
        # level-major, image-minor: as FCOSHead flattens
        flatten_imgs = torch.cat([
            torch.arange(num_imgs, device=p.device).repeat_interleave(
                p.size(0)) for p in points])
        flatten_strides = torch.cat([
            p.new_full((num_imgs * p.size(0), ), float(s))
            for p, s in zip(points, self.strides)])

        losses = dict()
        bg_class_ind = self.num_classes
        pos_inds = ((labels >= 0)
                    & (labels < bg_class_ind)).nonzero().reshape(-1)
        num_pos = torch.tensor(len(pos_inds), dtype=torch.float,
                               device=bbox_preds[0].device)
        num_pos = max(reduce_mean(num_pos), 1.0)
        loss_cls = self.loss_cls(flatten_cls_scores, labels,
                                 avg_factor=num_pos)
        if getattr(self.loss_cls, 'custom_accuracy', False):
            losses.update(self.loss_cls.get_accuracy(flatten_cls_scores,
                                                     labels))

        pos_bbox_preds = flatten_bbox_preds[pos_inds]
        pos_centerness = flatten_centerness[pos_inds]
        pos_bbox_targets = bbox_targets[pos_inds]
        pos_centerness_targets = self.centerness_target(pos_bbox_targets)
        centerness_denorm = max(
            reduce_mean(pos_centerness_targets.sum().detach()), 1e-6)

        if len(pos_inds) > 0:
            if self.norm_on_bbox:  # distances in strides while training
                pos_bbox_preds = pos_bbox_preds * flatten_strides[
                    pos_inds, None]
            zoomed = self.bbox_coder.decode(flatten_points[pos_inds],
                                            pos_bbox_preds)
            pos_decoded_bbox_preds = boxes_to_uniform(
                grids, zoomed, flatten_imgs[pos_inds])
            pos_decoded_target_preds = self.bbox_coder.decode(
                flat_mapped[pos_inds], pos_bbox_targets)
            loss_bbox = self.loss_bbox(
                pos_decoded_bbox_preds,
                pos_decoded_target_preds.to(pos_decoded_bbox_preds.dtype),
                weight=pos_centerness_targets,
                avg_factor=centerness_denorm)
            loss_centerness = self.loss_centerness(
                pos_centerness, pos_centerness_targets, avg_factor=num_pos)
        else:
            loss_bbox = pos_bbox_preds.sum()
            loss_centerness = pos_centerness.sum()

        losses['loss_cls'] = loss_cls
        losses['loss_bbox'] = loss_bbox
        losses['loss_centerness'] = loss_centerness
        return losses

    def get_mapped_targets(self, points: List[Tensor],
                           mapped: List[Tensor],
                           batch_gt_instances: InstanceList
                           ) -> Tuple[Tensor, Tensor, Tensor]:
        """FCOS's targets at each image's mapped priors (``mapped[i]``,
        all levels concatenated), the regress ranges and center sampling
        radius in uniform pixels.

        Returns:
            the labels, the (un-normalised, uniform pixels) regression
            targets and the mapped points, flattened level-major then
            image (as ``FCOSHead.loss_by_feat`` flattens its outputs).
        """
        assert len(points) == len(self.regress_ranges)
        num_points = [p.size(0) for p in points]
        regress_ranges = torch.cat([
            p.new_tensor(r)[None].expand_as(p)
            for p, r in zip(points, self.regress_ranges)])
        labels, targets = multi_apply(
            self._get_targets_single, batch_gt_instances, mapped,
            regress_ranges=regress_ranges, num_points_per_lvl=num_points)

        def level_major(per_image):
            split = [t.split(num_points, 0) for t in per_image]
            return torch.cat([t[lvl] for lvl in range(len(num_points))
                              for t in split])

        return level_major(labels), level_major(targets), level_major(mapped)


__all__ = ['FoveaFCOSHead', 'NO_GRIDS', 'to_uniform_points',
           'to_uniform_boxes']
