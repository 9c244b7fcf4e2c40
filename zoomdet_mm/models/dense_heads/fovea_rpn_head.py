"""FOVEA's original-space training for Faster R-CNN's RPN (Thavamani et al.,
ICCV 2021; their code is Faster R-CNN on mmdet 2.7).

The detector sees the zoomed image and its features stay zoomed (a plain
backbone, no ``LZUBackbone``), while the GT lives in the uniform resize's
canvas (``ZoomDetDataPreprocessor(box_space='uniform')``). With each
image's real zoom ``g`` (its data sample's ``zoom_feature_grid``: zoomed
canvas pixel -> source pixel) and the uniform scale ``s = canvas / source``
per axis, a zoomed canvas point ``p`` lies at
``u(p) = g.points_to_source(0, p) * s`` of the uniform canvas
(``models.utils.uniform_canvas``).

Training: the anchors of every level are mapped by ``u`` (both corners,
ordered) and mmdet's own assignment and sampling (``AnchorHead.get_targets``:
the assigner, the sampler, ``allowed_border`` in uniform pixels) run on
the mapped anchors against the uniform GT. The predicted deltas decode a
box in the zoomed canvas from the original anchor; its two corners are
mapped by ``u`` (differentiable in the deltas, and in the grid where it
carries a graph: ``detection_grad=True``) and the config's ``loss_bbox``
compares that box with its GT box: ``reg_decoded_bbox=True`` is required
(the deltas of a non-linear zoom are no target), with an IoU-type loss as
FOVEA (e.g. ``GIoULoss``). Classification is mmdet's with the mapped
anchors' labels.

Prediction (``proposal_space``): ``'zoomed'`` (default, for
``FoveaRoIHead``) keeps the proposals in the zoomed canvas, where the RoI
head pools their features (and maps them by ``u`` itself for its
assignment and its predictions); the NMS runs there too, as in FOVEA's
code. ``'uniform'`` (an RPN-only detector, whose proposals are its
predictions) maps them by ``u`` (clipped to the uniform canvas) before the
size filter and the NMS, as ``FoveaFCOSHead`` does.

With a uniform grid (zero offsets, source == canvas) ``u`` is the identity
and the head is exactly ``RPNHead`` (with the same ``reg_decoded_bbox`` /
``loss_bbox``). With the preprocessor disabled (a ``None`` binding) it is
``RPNHead`` too.
"""
from typing import List, Union

import torch
from mmdet.models.dense_heads import RPNHead
from mmdet.registry import MODELS
from mmdet.structures.bbox import BaseBoxes, cat_boxes, get_box_tensor
from mmdet.utils import InstanceList, OptInstanceList
from torch import Tensor

from ...structures import ZoomGrid
from ..utils.grid_binding import GridBindingMixin
from ..utils.uniform_canvas import (UniformPredictionMixin, boxes_to_uniform,
                              no_grids_message, not_decoded_message,
                              to_uniform_boxes)

_GRID_USER = ('FoveaRPNHead', 'anchors and boxes')
NO_GRIDS = no_grids_message(*_GRID_USER)


@MODELS.register_module()
class FoveaRPNHead(GridBindingMixin, UniformPredictionMixin, RPNHead):
    """``RPNHead`` assigning and regressing in the uniform canvas while its
    features are zoomed (FOVEA's original-space training).

    Use with ``data_preprocessor=dict(type='ZoomDetDataPreprocessor',
    box_space='uniform', zoom_generator=...)``, a plain backbone,
    ``roi_head=dict(type='FoveaRoIHead', ...)`` and the ``BoxWarpHook``;
    same arguments as ``RPNHead`` (``reg_decoded_bbox=True`` required),
    and:

    Args:
        proposal_space: where the proposals come out: ``'zoomed'`` (for
            ``FoveaRoIHead``, which pools them from the zoomed features) or
            ``'uniform'`` (mapped by ``u`` before the NMS: the RPN as the
            detector's last head).

    The grids are bound to it as to ``LZUBackbone`` (``bind_grids`` /
    ``hold_grids``, see ``models.utils.grid_binding``); a loss (or a
    ``'uniform'`` prediction) run with nothing bound raises.
    """

    _grid_user = _GRID_USER

    def __init__(self, *args, proposal_space: str = 'zoomed',
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if proposal_space not in ('zoomed', 'uniform'):
            raise ValueError("FoveaRPNHead proposal_space must be 'zoomed' "
                             f"or 'uniform', got {proposal_space!r}")
        if not self.reg_decoded_bbox:
            raise ValueError(not_decoded_message('FoveaRPNHead'))
        self.proposal_space = proposal_space

    def _maps_predictions(self) -> bool:
        return self.proposal_space == 'uniform'

    # ------------------------------------------------------------------
    # training: anchors mapped for the assignment, boxes for the loss
    # ------------------------------------------------------------------
    def mapped_anchors(self, grids: List[ZoomGrid],
                       anchor_list: List[List[Tensor]]
                       ) -> List[List[Tensor]]:
        """Per image and level, the anchors mapped by that image's ``u``
        (both corners, ordered; no graph: they only assign)."""
        out = []
        for grid, levels in zip(grids, anchor_list):
            flat = get_box_tensor(cat_boxes(levels))
            mapped = to_uniform_boxes(grid.detach(), flat).to(flat.dtype)
            out.append(list(mapped.split([len(a) for a in levels])))
        return out

    def get_targets(self,
                    anchor_list: List[List[Union[Tensor, BaseBoxes]]],
                    valid_flag_list: List[List[Tensor]],
                    batch_gt_instances: InstanceList,
                    batch_img_metas: List[dict],
                    batch_gt_instances_ignore: OptInstanceList = None,
                    unmap_outputs: bool = True,
                    return_sampling_results: bool = False) -> tuple:
        """``AnchorHead.get_targets`` at the anchors mapped by each image's
        ``u`` (the zoomed anchors themselves when not zoomed): labels and
        weights of the zoomed anchors, GT boxes (uniform canvas) as the
        regression targets."""
        grids = self._grids(len(anchor_list))
        if grids is not None:
            anchor_list = self.mapped_anchors(grids, anchor_list)
        return super().get_targets(
            anchor_list, valid_flag_list, batch_gt_instances,
            batch_img_metas, batch_gt_instances_ignore,
            unmap_outputs=unmap_outputs,
            return_sampling_results=return_sampling_results)

    def loss_by_feat_single(self, cls_score: Tensor, bbox_pred: Tensor,
                            anchors: Tensor, labels: Tensor,
                            label_weights: Tensor, bbox_targets: Tensor,
                            bbox_weights: Tensor, avg_factor: int) -> tuple:
        """``AnchorHead.loss_by_feat_single`` with the boxes decoded at the
        zoomed ``anchors`` ``(N, A, 4)`` mapped by each image's ``u`` (those
        with a regression weight) before ``loss_bbox``."""
        grids = self._grids(cls_score.size(0))
        if grids is None:  # the preprocessor is disabled: not zoomed
            return super().loss_by_feat_single(
                cls_score, bbox_pred, anchors, labels, label_weights,
                bbox_targets, bbox_weights, avg_factor)
        labels = labels.reshape(-1)
        label_weights = label_weights.reshape(-1)
        cls_score = cls_score.permute(0, 2, 3,
                                      1).reshape(-1, self.cls_out_channels)
        loss_cls = self.loss_cls(
            cls_score, labels, label_weights, avg_factor=avg_factor)
        target_dim = bbox_targets.size(-1)
        bbox_targets = bbox_targets.reshape(-1, target_dim)
        bbox_weights = bbox_weights.reshape(-1, target_dim)
        bbox_pred = bbox_pred.permute(0, 2, 3,
                                      1).reshape(-1,
                                                 self.bbox_coder.encode_size)
        num_imgs, num_anchors = anchors.shape[:2]
        anchors = anchors.reshape(-1, anchors.size(-1))
        bbox_pred = get_box_tensor(self.bbox_coder.decode(anchors, bbox_pred))
        # image-major rows, as the anchors are; only the weighted ones move
        img_ids = torch.arange(num_imgs, device=bbox_pred.device
                               ).repeat_interleave(num_anchors)
        img_ids = img_ids.masked_fill(~(bbox_weights > 0).any(-1), -1)
        bbox_pred = boxes_to_uniform(grids, bbox_pred, img_ids)
        loss_bbox = self.loss_bbox(
            bbox_pred, bbox_targets, bbox_weights, avg_factor=avg_factor)
        return loss_cls, loss_bbox

    def loss_by_feat(self,
                     cls_scores: List[Tensor],
                     bbox_preds: List[Tensor],
                     batch_gt_instances: InstanceList,
                     batch_img_metas: List[dict],
                     batch_gt_instances_ignore: OptInstanceList = None
                     ) -> dict:
        """``RPNHead.loss_by_feat`` (``loss_rpn_cls``, ``loss_rpn_bbox``)
        through the mapped ``get_targets`` and ``loss_by_feat_single``;
        raises when no grids are bound."""
        self._grids(cls_scores[0].size(0))  # the error before any work
        return super().loss_by_feat(
            cls_scores, bbox_preds, batch_gt_instances, batch_img_metas,
            batch_gt_instances_ignore=batch_gt_instances_ignore)


__all__ = ['FoveaRPNHead', 'NO_GRIDS']
