from .data_preprocessor import ZoomDetDataPreprocessor
from .offset_net import OffsetNet
from .random_offsets import RandomOffsets
from .zoom_loss import ZoomLoss

__all__ = ['OffsetNet', 'RandomOffsets', 'ZoomLoss',
           'ZoomDetDataPreprocessor']
