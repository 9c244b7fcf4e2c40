"""Data preprocessors that zoom each batch: ZoomDet's for any mmdet detector
and the YOLO one for mmyolo's collated training dict; and the moves of data
samples between the original, source and canvas spaces (``spaces``)."""
from .spaces import predictions_to_original, samples_to_canvas, \
    set_canvas_meta
from .yolo import ZoomDetYOLOv5DataPreprocessor
from .zoomdet import ZoomDetDataPreprocessor

__all__ = [
    'ZoomDetDataPreprocessor', 'ZoomDetYOLOv5DataPreprocessor',
    'predictions_to_original', 'samples_to_canvas', 'set_canvas_meta'
]
