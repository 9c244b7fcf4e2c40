"""Datasets of drone (UAV) images, of the paper's natural-scene
(Argoverse-HD) and remote-sensing (DIOR) experiments, and the zoom's
pipeline transforms, registered in mmdet's ``DATASETS`` / ``TRANSFORMS``."""
from .argoverse import ArgoverseHDDataset
from .dior import DIORDataset
from .synthetic_drone import (SyntheticDroneDataset, SyntheticDroneSpec,
                              make_synthetic_drone)
from .transforms import PackZoomDetInputs, ZoomResize
from .uav import SeaDronesSeeDataset, UAVDTDataset, VisDroneDataset

__all__ = ['VisDroneDataset', 'UAVDTDataset', 'SeaDronesSeeDataset',
           'ZoomResize', 'PackZoomDetInputs', 'SyntheticDroneDataset',
           'SyntheticDroneSpec', 'make_synthetic_drone',
           'ArgoverseHDDataset', 'DIORDataset']
