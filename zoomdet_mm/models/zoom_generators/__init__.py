"""Zoom generators: registered modules that make the batch's ZoomGrid."""
from .base import ZoomGenerator, ZoomLayout
from .kde import KDEGenerator
from .offset_field import OffsetFieldGenerator
from .saliency import SaliencyGenerator

__all__ = ['ZoomGenerator', 'ZoomLayout', 'OffsetFieldGenerator',
           'SaliencyGenerator', 'KDEGenerator']
