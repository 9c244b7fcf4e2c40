"""Metrics registered in mmdet's ``METRICS``."""
from .dense_coco_metric import (AI_TOD_RANGES, COCO_RANGES, VISDRONE_MAX_DETS,
                                DenseCocoMetric)
from .zoom_ratio_metric import ZoomRatioMetric

__all__ = [
    'DenseCocoMetric', 'ZoomRatioMetric', 'AI_TOD_RANGES', 'COCO_RANGES',
    'VISDRONE_MAX_DETS'
]
