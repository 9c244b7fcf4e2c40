"""ZoomRatioMetric: how much the zoom enlarges GT objects (paper ZR)."""
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from mmdet.registry import METRICS
from mmdet.structures.bbox import BaseBoxes
from mmengine.evaluator import BaseMetric

from ..structures import ZoomFrame

#: COCO's size edges on box area, in original-image pixels^2.
SIZE_BUCKETS: Tuple[Tuple[str, float, float], ...] = (
    ('s', 0.0, 32.0**2), ('m', 32.0**2, 96.0**2), ('l', 96.0**2, np.inf))


@METRICS.register_module()
class ZoomRatioMetric(BaseMetric):
    """Mean zoom ratios of GT boxes by COCO size (paper Tables 1-2).

    Two ratios per box, both relative to the plain resize (a uniform model
    scores 1.00; a sample that was not zoomed counts 1.0 per box):

    - ``ZRbox_s / _m / _l`` and ``ZRbox``: the paper's ZR, "the box area
      after zooming divided by the original box area": the area of the
      transformed box (``ZoomGrid.box_magnification``, exact transform).
    - ``ZR_s / _m / _l`` and ``ZR``: the mask ratio of eq. 9 that the zoom
      loss trains (``ZoomGrid.magnification``): the share of canvas pixels
      that sample the box. It sees what happens inside a box and is 0 for
      a box the canvas does not show, where the box ratio reads only the
      two corners.

    The ratios are computed by the box-warp hook when it maps the
    predictions back (``zoom_gt_ratios``: it then releases the grid), or
    here from a kept ``zoom_grid``. Buckets are measured on the GT box area
    in original-image pixels with half-open edges: small ``< 32^2``, medium
    ``[32^2, 96^2)``, large ``>= 96^2`` (each box in one bucket; COCOeval's
    closed ranges count a box of exactly 32^2 in both small and medium). A
    bucket without boxes reports -1. Ignored boxes (``ignored_instances``)
    are left out.

    GT boxes are read from each sample's ``gt_instances`` in original-image
    coordinates, as mmdet's test pipelines give them (annotations loaded
    after the resize). Results are gathered across ranks by ``BaseMetric``.

    Use beside CocoMetric::

        val_evaluator = [dict(type='CocoMetric', ann_file=...),
                         dict(type='ZoomRatioMetric')]
    """

    default_prefix: Optional[str] = 'zoom'

    def process(self, data_batch: dict, data_samples: Sequence[dict]) -> None:
        for sample in data_samples:
            boxes = sample['gt_instances']['bboxes']
            if isinstance(boxes, BaseBoxes):
                boxes = boxes.tensor
            boxes = torch.as_tensor(boxes, dtype=torch.float32).reshape(-1, 4)
            areas = ((boxes[:, 2] - boxes[:, 0]).clamp(min=0)
                     * (boxes[:, 3] - boxes[:, 1]).clamp(min=0))
            ratios = sample.get('zoom_gt_ratios')
            grid = sample.get('zoom_grid')
            if ratios is None and grid is not None:
                ratios = ZoomFrame(
                    tuple(sample.get('scale_factor', (1.0, 1.0))),
                    grid=grid).zoom_ratios(boxes)
            if ratios is None:
                mask = box = torch.ones(len(boxes))
            else:
                mask, box = ratios['mask'], ratios['box']
                if len(mask) != len(boxes) or len(box) != len(boxes):
                    raise ValueError(
                        f'zoom_gt_ratios hold {len(mask)} ratios for '
                        f'{len(boxes)} GT boxes: the GT changed after the '
                        'box-warp hook computed them')
            self.results.append((areas.numpy(), _numpy(mask), _numpy(box)))

    def compute_metrics(self, results: List[tuple]) -> Dict[str, float]:
        def column(k: int) -> np.ndarray:
            return np.concatenate([r[k] for r in results]) if results else \
                np.zeros(0)

        areas = column(0)
        metrics = {}
        for prefix, ratios in (('ZR', column(1)), ('ZRbox', column(2))):
            for name, lo, hi in SIZE_BUCKETS:
                chosen = (areas >= lo) & (areas < hi)
                metrics[f'{prefix}_{name}'] = float(ratios[chosen].mean()) \
                    if chosen.any() else -1.0
            metrics[prefix] = float(ratios.mean()) if len(ratios) else -1.0
        return metrics


def _numpy(values) -> np.ndarray:
    return torch.as_tensor(values).detach().float().cpu().numpy()
