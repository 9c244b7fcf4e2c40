"""The zoom loss (eq. 8-10) as an mmdet loss module."""
from .zoom_loss import ZOOM_LOSS_PRESETS, ZoomLoss

__all__ = ['ZoomLoss', 'ZOOM_LOSS_PRESETS']
