"""Pictures of the zoom: boxes, canvases and magnification heat maps."""
from .zoom_pictures import (colorize, colour_bar, crop, densest_window,
                            draw_boxes, heat_map_with_bar, panel_grid,
                            side_by_side)

__all__ = ['colorize', 'colour_bar', 'crop', 'densest_window', 'draw_boxes',
           'heat_map_with_bar', 'panel_grid', 'side_by_side']
