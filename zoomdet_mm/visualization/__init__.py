"""Pictures of the zoom: boxes, canvases and magnification heat maps."""
from .zoom_pictures import (colorize, crop, densest_window, draw_boxes,
                            side_by_side)

__all__ = ['colorize', 'crop', 'densest_window', 'draw_boxes',
           'side_by_side']
