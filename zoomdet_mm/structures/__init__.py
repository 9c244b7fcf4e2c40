"""The zoom core: pure PyTorch, no mmdet.

``ZoomGrid`` maps between a source image and its zoomed canvas (pixels,
points, boxes, zoom ratios, features); ``zoom_loss`` is the paper's eq.
10; ``saliency`` turns a saliency map into lattice positions.
"""
from .boxes import (aligned_iou, box_area, clip_and_hold, corner_displacement,
                    sort_corners)
from .coords import normalized_to_pixel, pixel_to_normalized
from .frames import ZoomFrame
from .saliency import attraction, box_kde, gaussian_kernel_1d
from .zoom_grid import ZoomGrid
from .zoom_loss import zoom_loss

__all__ = [
    'ZoomGrid', 'zoom_loss', 'aligned_iou',
    'box_area', 'clip_and_hold', 'corner_displacement', 'sort_corners',
    'normalized_to_pixel', 'pixel_to_normalized', 'attraction', 'box_kde',
    'gaussian_kernel_1d'
]
