"""Datasets of drone (UAV) images and the zoom's pipeline transform,
registered in mmdet's ``DATASETS`` / ``TRANSFORMS``."""
from .synthetic_drone import (SyntheticDroneDataset, SyntheticDroneSpec,
                              make_synthetic_drone)
from .transforms import ZoomResize
from .uav import SeaDronesSeeDataset, UAVDTDataset, VisDroneDataset

__all__ = ['VisDroneDataset', 'UAVDTDataset', 'SeaDronesSeeDataset',
           'ZoomResize', 'SyntheticDroneDataset', 'SyntheticDroneSpec',
           'make_synthetic_drone']
