"""Data preprocessors that zoom each batch: ZoomDet's for any mmdet detector
and the YOLO one for mmyolo's collated training dict."""
from .yolo import ZoomDetYOLOv5DataPreprocessor
from .zoomdet import ZoomDetDataPreprocessor

__all__ = ['ZoomDetDataPreprocessor', 'ZoomDetYOLOv5DataPreprocessor']
