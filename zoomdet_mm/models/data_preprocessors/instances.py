"""The zoom of a training batch's annotations: GT and ignored boxes,
instance masks and semantic maps move from the source onto the canvas, and
each sample keeps the zoom ratios of its GT boxes for the zoom loss."""
from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np
import torch
import torch.nn as nn
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import BaseBoxes
from mmdet.structures.mask import BitmapMasks, PolygonMasks
from mmengine.structures import InstanceData
from torch import Tensor

from ...structures import ZoomFrame, ZoomGrid

Shape = Tuple[int, int]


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


@dataclass(frozen=True)
class InstanceZoom:
    """How a batch's annotations move onto the canvas (the preprocessor's
    settings, passed explicitly).

    Attributes:
        zoom_loss: the ``ZoomLoss`` (its ``applies_to`` picks the boxes it
            trains on, by their size in original pixels).
        box_transform: ``'nearest'`` or ``'exact'`` (``ZoomGrid.to_zoomed``).
        box_space: ``'zoomed'`` or ``'uniform'`` (LZU, FOVEA's original-space
            training: no GT box is unseen, the unzoomed features cover it).
        detection_grad: whether the detection loss reaches the zoom (FOVEA's
            ``zoom_feature_grid`` keeps the grid's graph in training).
        pad_mask: masks padded to the batch canvas (mmdet's ``pad_mask``).
        mask_pad_value: their padding value.
        pad_seg: semantic maps padded to the batch canvas.
        seg_pad_value: their padding value.
    """

    zoom_loss: nn.Module
    box_transform: str = 'nearest'
    box_space: str = 'zoomed'
    detection_grad: bool = True
    pad_mask: bool = False
    mask_pad_value: float = 0.0
    pad_seg: bool = False
    seg_pad_value: float = 255.0


def box_tensor(boxes) -> Tensor:
    """The ``(N, 4)`` tensor of a Tensor or ``BaseBoxes``."""
    return boxes.tensor if isinstance(boxes, BaseBoxes) else boxes


def like_boxes(boxes, tensor: Tensor):
    """``tensor`` in the box type of ``boxes`` (Tensor or BaseBoxes)."""
    return type(boxes)(tensor) if isinstance(boxes, BaseBoxes) else tensor


def fill_missing_gt(samples: Sequence[DetDataSample],
                    device: torch.device) -> None:
    """Give a training sample without ``gt_instances`` (a semi-supervised
    or custom pipeline; mmdet's own preprocessor accepts it) an empty one:
    it trains as an image with no boxes and no ignored boxes."""
    for sample in samples:
        if 'gt_instances' not in sample:
            sample.gt_instances = InstanceData(
                bboxes=torch.zeros(0, 4, device=device),
                labels=torch.zeros(0, dtype=torch.long, device=device))


def gt_to_canvas(grid: ZoomGrid, box_grid: ZoomGrid,
                 samples: List[DetDataSample], how: InstanceZoom) -> None:
    """Move the training annotations of ``samples`` onto the canvas (in
    place).

    GT and ignored boxes and instance masks move by ``box_grid`` (the image
    grid, detached, or LZU's uniform one); each sample gets its pending
    ``zoom_ratios`` (differentiable through the image ``grid``) for the
    boxes the loss applies to, and the GT boxes that the zoomed canvas
    does not show move to ``ignored_instances`` (counted in
    ``zoom_unseen``). Every sample must carry ``gt_instances``
    (``fill_missing_gt``).
    """
    gt = [box_tensor(s.gt_instances.bboxes) for s in samples]
    ratios = grid.magnification(gt)
    for s, b, m in zip(samples, gt, ratios):
        # loss boxes chosen by their size in original-image pixels
        frame = ZoomFrame.of_meta(s.metainfo.get('zoom_source_meta',
                                                 s.metainfo))
        wh = frame.to_original((b[:, 2:] - b[:, :2]).clamp(min=0))
        chosen = how.zoom_loss.applies_to(wh.prod(dim=1).sqrt())
        s.set_metainfo(dict(zoom_ratios=PendingZoomRatios(m[chosen])))
        # No canvas pixel's footprint reaches these boxes (e.g. a border
        # strip the field pulled in): trained as positives they would be
        # minimum-size boxes at the canvas edge. (Unzoomed features still
        # cover every uniform cell: LZU keeps them.)
        unseen = (m.detach() <= 0).to(b.device)
        if how.box_space == 'uniform':
            unseen = torch.zeros_like(unseen)
        s.set_metainfo(dict(zoom_unseen=int(unseen.sum())))
        if unseen.any():
            move_to_ignored(s, unseen)
    for key in ('gt_instances', 'ignored_instances'):
        if not any(key in s for s in samples):
            continue
        found = [getattr(s, key).bboxes if key in s else
                 gt[0].new_zeros(0, 4) for s in samples]
        zoomed = box_grid.to_zoomed(
            [box_tensor(b).detach() for b in found], mode=how.box_transform)
        for s, b, z in zip(samples, found, zoomed):
            if key in s:
                getattr(s, key).bboxes = like_boxes(b, z.to(
                    box_tensor(b).dtype))
    for i, s in enumerate(samples):
        if 'masks' in s.gt_instances:
            s.gt_instances.masks = masks_to_canvas(
                box_grid, i, s.gt_instances.masks, how)


def canvas_extent(grid: ZoomGrid, index: int, padded: bool) -> Shape:
    """Image ``index``'s canvas ``(h, w)``, or the batch's padded one."""
    return grid.out_pad_shape if padded else grid.out_shapes[index]


def masks_to_canvas(grid: ZoomGrid, index: int, masks, how: InstanceZoom):
    """Instance masks of image ``index`` -> its canvas: bitmaps by nearest
    resampling, polygons through the box transform's point map
    (``how.box_transform``). Padded to the batch canvas with
    ``how.pad_mask`` (as the parent pads them)."""
    h, w = canvas_extent(grid, index, how.pad_mask)
    if isinstance(masks, PolygonMasks):
        zoomed = [[grid.points_to_zoomed(
            index, torch.as_tensor(p, dtype=grid.grid.dtype,
                                   device=grid.grid.device).reshape(-1, 2),
            mode=how.box_transform).reshape(-1).cpu().numpy().astype(p.dtype)
                   for p in polygons] for polygons in masks.masks]
        return PolygonMasks(zoomed, h, w)
    if not isinstance(masks, BitmapMasks):
        raise TypeError('ZoomDetDataPreprocessor warps BitmapMasks and '
                        'PolygonMasks, got gt_instances.masks of type '
                        f'{type(masks).__name__}')
    bitmaps = torch.from_numpy(np.ascontiguousarray(masks.masks))
    zoomed = nearest_to_canvas(grid, index, bitmaps,
                               float(how.mask_pad_value), (h, w))
    return BitmapMasks(zoomed.cpu().numpy().astype(masks.masks.dtype), h, w)


def pixel_labels_to_canvas(grid: ZoomGrid, samples: List[DetDataSample],
                           how: InstanceZoom) -> None:
    """``gt_sem_seg`` (and panoptic ``gt_sem_seg``) -> canvas, nearest,
    ``how.seg_pad_value`` outside the image; padded to the batch canvas
    with ``how.pad_seg``."""
    for i, s in enumerate(samples):
        if 'gt_sem_seg' not in s:
            continue
        seg = s.gt_sem_seg.sem_seg
        extent = canvas_extent(grid, i, how.pad_seg)
        zoomed = nearest_to_canvas(grid, i, seg, float(how.seg_pad_value),
                                   extent)
        s.gt_sem_seg.sem_seg = zoomed.to(seg.dtype)


def nearest_to_canvas(grid: ZoomGrid, index: int, maps: Tensor,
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


def move_to_ignored(sample: DetDataSample, unseen: Tensor) -> None:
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
        return type(a).cat([a, type(a)(box_tensor(b))])
    return torch.cat([a, box_tensor(b).to(a)])
