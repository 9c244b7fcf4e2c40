"""Pictures of the zoom: boxes, canvases and magnification heat maps, and
which GT boxes each detector found or missed."""
from .found_missed import (DIFFER_COLOR, FOUND_COLOR, MISSED_COLOR,
                           disagreement, disagreement_window,
                           draw_found_missed, found_gt, found_missed_panels)
from .zoom_pictures import (colorize, colour_bar, crop, densest_window,
                            draw_boxes, heat_map_with_bar, panel_grid,
                            side_by_side)

__all__ = [
    'colorize', 'colour_bar', 'crop', 'densest_window', 'draw_boxes',
    'heat_map_with_bar', 'panel_grid', 'side_by_side', 'DIFFER_COLOR',
    'FOUND_COLOR', 'MISSED_COLOR', 'disagreement', 'disagreement_window',
    'draw_found_missed', 'found_gt', 'found_missed_panels'
]
