from .backbones import LZUBackbone
from .data_preprocessor import ZoomDetDataPreprocessor
from .dense_heads import FoveaFCOSHead
from .offset_net import OffsetNet
from .random_offsets import RandomOffsets
from .zoom_generators import (KDEGenerator, OffsetFieldGenerator,
                              SaliencyGenerator, ZoomGenerator, ZoomLayout)
from .zoom_loss import ZOOM_LOSS_PRESETS, ZoomLoss

__all__ = ['OffsetNet', 'RandomOffsets', 'ZoomLoss', 'ZOOM_LOSS_PRESETS',
           'ZoomDetDataPreprocessor', 'ZoomGenerator', 'ZoomLayout',
           'OffsetFieldGenerator', 'SaliencyGenerator', 'KDEGenerator',
           'LZUBackbone', 'FoveaFCOSHead']
