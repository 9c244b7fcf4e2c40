"""Zoom generators: registered modules that make the batch's ZoomGrid."""
from .base import ZoomGenerator, ZoomLayout
from .offset_field import OffsetFieldGenerator

__all__ = ['ZoomGenerator', 'ZoomLayout', 'OffsetFieldGenerator']
