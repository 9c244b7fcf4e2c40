"""Inference outside a Runner: attach the box-warp hook to a detector built
by ``mmdet.apis.init_detector`` or held by ``DetInferencer``::

    model = init_detector(cfg, checkpoint, device='cpu')
    zoomdet_mm.attach(model)
    result = inference_detector(model, image)   # boxes in image pixels
"""
from ..engine import attach, detach
from .cost import (allocator_settings, count_flops, detector_flops,
                   paired_ratio_quartiles, round_robin_samples,
                   time_round_robin)

__all__ = [
    'attach', 'detach', 'allocator_settings', 'count_flops',
    'detector_flops', 'paired_ratio_quartiles', 'round_robin_samples', 'time_round_robin'
]
