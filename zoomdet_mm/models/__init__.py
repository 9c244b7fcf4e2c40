from .backbones import FeatureOffsets, FeatureZoomBackbone, LZUBackbone
from .data_preprocessors import (ZoomDetDataPreprocessor,
                                 ZoomDetYOLOv5DataPreprocessor)
from .dense_heads import FoveaFCOSHead, FoveaRPNHead
from .detectors import TwoPassZoomDetector
from .losses import ZOOM_LOSS_PRESETS, ZoomLoss
from .roi_heads import FoveaRoIHead
from .zoom_generators import (KDEGenerator, OffsetFieldGenerator, OffsetNet,
                              RandomOffsets, SaliencyGenerator, ZoomGenerator,
                              ZoomLayout)

__all__ = ['OffsetNet', 'RandomOffsets', 'ZoomLoss', 'ZOOM_LOSS_PRESETS',
           'ZoomDetDataPreprocessor', 'ZoomGenerator', 'ZoomLayout',
           'OffsetFieldGenerator', 'SaliencyGenerator', 'KDEGenerator',
           'LZUBackbone', 'FeatureZoomBackbone', 'FeatureOffsets',
           'FoveaFCOSHead', 'FoveaRPNHead', 'FoveaRoIHead',
           'ZoomDetYOLOv5DataPreprocessor', 'TwoPassZoomDetector']
