"""Measuring what a detector costs: FLOPs and interleaved timings."""
import copy
import os
import statistics
import time
from functools import partial
from typing import Callable, Dict, List

import torch
import torch.nn as nn
from mmengine.analysis import get_model_complexity_info

from ..engine.box_warp import feature_grids
from ..models import ZoomDetDataPreprocessor


#: The environment that decides how a CPU process allocates memory:
#: glibc's malloc tunables and a preloaded allocator (jemalloc, tcmalloc).
#: A large-canvas training step can take twice as long under glibc's
#: defaults (docs/cost.md), so timings record them.
ALLOCATOR_VARIABLES = ('MALLOC_MMAP_THRESHOLD_', 'MALLOC_TRIM_THRESHOLD_',
                       'MALLOC_TOP_PAD_', 'MALLOC_ARENA_MAX', 'LD_PRELOAD')


def allocator_settings() -> Dict[str, str]:
    """The :data:`ALLOCATOR_VARIABLES` set in this process's environment
    (empty: glibc's defaults)."""
    return {k: os.environ[k] for k in ALLOCATOR_VARIABLES if k in os.environ}


def sync(device: str) -> None:
    if str(device).startswith('cuda'):
        torch.cuda.synchronize()


def round_robin_samples(fns: Dict[str, Callable[[], object]], repeat: int,
                        device: str = 'cpu', warmup: int = 1
                        ) -> Dict[str, List[float]]:
    """Seconds of each call of each step, ``repeat`` calls each, the steps
    run in turns whose order flips every round (A B, B A, ...), so a drift
    of the machine hits every step alike and round ``k``'s calls are
    neighbours in time; ``warmup`` untimed calls of each first."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    times: Dict[str, List[float]] = {k: [] for k in fns}
    order = list(fns)
    for _ in range(repeat):
        for name in order:
            sync(device)
            start = time.perf_counter()
            fns[name]()
            sync(device)
            times[name].append(time.perf_counter() - start)
        order.reverse()
    return times


def time_round_robin(fns: Dict[str, Callable[[], object]], repeat: int,
                     device: str = 'cpu', warmup: int = 1
                     ) -> Dict[str, float]:
    """Median seconds of each step, timed by ``round_robin_samples``."""
    return {k: statistics.median(v) for k, v in round_robin_samples(
        fns, repeat, device, warmup).items()}


def paired_ratio_quartiles(numerator: List[float],
                           denominator: List[float]) -> List[float]:
    """Quartiles ``[q1, median, q3]`` of the per-round ratios of two
    ``round_robin_samples`` series: how far one timing's ratio can be
    trusted (each round's pair ran side by side)."""
    ratios = [a / b for a, b in zip(numerator, denominator)]
    if len(ratios) < 2:
        return ratios * 3
    q1, q2, q3 = statistics.quantiles(ratios, n=4, method='inclusive')
    return [q1, q2, q3]


def detector_flops(model: nn.Module, data: dict) -> float:
    """FLOPs of the detector traced on the preprocessed ``data`` (the
    canvas, for a zoom): what mmdet's ``get_flops.py`` counts."""
    forward = model.forward
    model.forward = partial(forward, data_samples=data['data_samples'])
    try:
        # the tracer calls model(inputs): LZU's backbone gets its grids here
        with feature_grids(model, data['inputs'], data['data_samples']):
            info = get_model_complexity_info(
                model, inputs=(data['inputs'], ), show_table=False,
                show_arch=False)
    finally:
        model.forward = forward
    return float(info['flops'])


def count_flops(model: nn.Module, batch: dict) -> Dict[str, float]:
    """FLOPs (mmengine's multiply-add count) of one test forward on
    ``batch`` (a dataloader batch), and the parameters.

    The counter sees the detector on its input; for ZoomDet the zoom
    generator's network on its input is counted too, and each bilinear
    resampling as 4 multiply-adds per output value (``grid_sample`` is
    invisible to it): the image's and the small input's, or, for
    ZoomDet-rb (whose offset convolution the traced backbone holds), every
    returned feature level's.
    """
    data = model.data_preprocessor(copy.deepcopy(batch), False)
    flops = detector_flops(model, data)
    pre = model.data_preprocessor
    if isinstance(pre, ZoomDetDataPreprocessor) and pre.enabled and \
            pre.zoom_on == 'features':
        # ZoomDet-rb: the offset convolution is in the traced backbone; add
        # the resampling of every level it returns (and of the image, when
        # the canvas is not the source)
        with feature_grids(model, data['inputs'],
                           copy.deepcopy(data['data_samples'])):
            levels = model.backbone(data['inputs'])
        levels = [levels] if isinstance(levels, torch.Tensor) else levels
        flops += 4 * sum(f.numel() for f in levels)
        sample = data['data_samples'][0]
        if tuple(sample.img_shape) != tuple(
                sample.zoom_source_meta['img_shape']):
            flops += 4 * data['inputs'].numel()
    elif isinstance(pre, ZoomDetDataPreprocessor) and pre.enabled:
        sample = data['data_samples'][0]
        source = batch['inputs'][0][None].to(data['inputs'].device).float()
        small = pre.make_offset_input(source, [tuple(source.shape[-2:])],
                                      [tuple(sample.img_shape)],
                                      tuple(sample.batch_input_shape))
        network = pre.zoom_generator.image_network
        if network is not None and any(p.numel()
                                       for p in network.parameters()):
            offset_info = get_model_complexity_info(
                network, inputs=(small,), show_table=False,
                show_arch=False)
            flops += float(offset_info['flops'])
        flops += 4 * (small.numel() + data['inputs'].numel())
    params = sum(p.numel() for p in model.parameters())
    return dict(flops=flops, params=float(params))
