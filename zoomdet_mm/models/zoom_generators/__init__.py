"""Zoom generators: registered modules that make the batch's ZoomGrid, the
networks they run (OffsetNet) and the random-warp controls."""
from .base import ZoomGenerator, ZoomLayout
from .kde import KDEGenerator
from .offset_field import OffsetFieldGenerator
from .offset_net import OffsetNet
from .random_offsets import RandomOffsets
from .saliency import SaliencyGenerator

__all__ = ['ZoomGenerator', 'ZoomLayout', 'OffsetFieldGenerator',
           'SaliencyGenerator', 'KDEGenerator', 'OffsetNet', 'RandomOffsets']
