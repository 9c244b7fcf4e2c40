"""Compute: the train-step ratios before training, FLOPs and latency after.

Every timing runs the rows in alternating order (A B B A ...,
:func:`zoomdet_mm.apis.round_robin_samples`), so that a machine whose speed
drifts meets both rows alike.
"""
import copy
import statistics
from typing import Callable, Dict, Optional

import torch
from mmengine.config import Config
from mmengine.dataset import pseudo_collate
from mmengine.optim import build_optim_wrapper
from mmengine.registry import init_default_scope
from mmengine.runner import Runner, load_checkpoint

from mmdet.registry import DATASETS, MODELS
from ..apis import (attach, count_flops, paired_ratio_quartiles,
                    round_robin_samples)
from ..engine.box_warp import unwrap_detector, zoom_preprocessor
from ..models import TwoPassZoomDetector
from .rows import MATCHED_TO, Row, timed_base


def build_model(cfg: Config, checkpoint: Optional[str] = None,
                keep_grid: bool = True) -> torch.nn.Module:
    """The config's detector (initialised, or loaded from ``checkpoint``),
    with the box-warp hook attached where it zooms (predictions keep their
    grid for the pictures, unless ``keep_grid=False``)."""
    init_default_scope(cfg.get('default_scope', 'mmdet'))
    model = MODELS.build(cfg.model)
    model.init_weights()
    if checkpoint is not None:
        load_checkpoint(model, checkpoint, map_location='cpu',
                        logger='silent')
    if zoom_preprocessor(unwrap_detector(model)) is not None:
        attach(model, keep_grid=keep_grid)
    return model


def train_step(cfg: Config) -> Callable[[], None]:
    """One training iteration of the config as the Runner runs it: the next
    batch from its train dataloader, then ``train_step`` with its optimiser."""
    model = build_model(cfg).train()
    optim = build_optim_wrapper(model, cfg.optim_wrapper)
    batches = iter(Runner.build_dataloader(cfg.train_dataloader,
                                           seed=cfg.randomness.seed))

    def step() -> None:
        model.train_step(next(batches), optim)

    return step


def measure_train_ratio(cfgs: Dict[str, Config], steps: int, warmup: int,
                        log: Callable[[str], None] = print
                        ) -> Dict[str, object]:
    """Median train-step seconds of each config, timed in alternating
    order; ``ratio`` = second / first (of the medians), and
    ``ratio_quartiles``, those of the ratios of the steps run side by side
    (the timing's own spread)."""
    names = list(cfgs)
    log(f'timing train steps of {names}, alternating, {steps} each')
    samples = round_robin_samples(
        {n: train_step(c) for n, c in cfgs.items()}, steps, warmup=warmup)
    times = {n: statistics.median(v) for n, v in samples.items()}
    out: Dict[str, object] = {f'{n}_s': times[n] for n in names}
    out['ratio'] = times[names[1]] / times[names[0]]
    out['ratio_quartiles'] = paired_ratio_quartiles(samples[names[1]],
                                                    samples[names[0]])
    log('train step: ' + ', '.join(f'{n} {times[n]:.3f} s' for n in names)
        + f', ratio {out["ratio"]:.3f} (paired quartiles '
        + ' / '.join(f'{q:.3f}' for q in out['ratio_quartiles']) + ')')
    return out


def measure_cost(cfgs: Dict[str, Config], checkpoints: Dict[str, str],
                 images: int, log: Callable[[str], None] = print
                 ) -> Dict[str, dict]:
    """Per row: FLOPs and parameters on the first test image, and median
    inference ms per test image end to end (decode, pipeline, model,
    unwarp), the rows taking turns image by image, alternating order.

    Timed as a user predicts: the test pipeline without
    ``LoadAnnotations`` and the zoom grid released, so ZoomDet pays no GT
    bookkeeping (the zoom ratios of GT boxes that evaluation needs).
    """
    models, datasets, out = {}, {}, {}
    for name, cfg in cfgs.items():
        models[name] = build_model(cfg, checkpoints[name],
                                   keep_grid=False).eval()
        dataset = copy.deepcopy(cfg.test_dataloader.dataset)
        dataset.pipeline = [t for t in dataset.pipeline
                            if t['type'] != 'LoadAnnotations']
        datasets[name] = DATASETS.build(dataset)
        model, passes = models[name], 1
        if isinstance(model, TwoPassZoomDetector):  # two detector passes
            model, passes = model.module, 2
        with torch.no_grad():
            out[name] = count_flops(model,
                                    pseudo_collate([datasets[name][0]]))
        out[name]['flops'] *= passes
    count = min(images, *(len(d) for d in datasets.values()))

    def infer(name: str) -> Callable[[], None]:
        position = [0]

        def step() -> None:
            item = datasets[name][position[0] % count]
            position[0] += 1
            models[name].test_step(pseudo_collate([item]))

        return step

    log(f'timing inference of {list(cfgs)} on {count} test images')
    with torch.no_grad():
        samples = round_robin_samples({n: infer(n) for n in cfgs}, count)
    for name in cfgs:
        out[name]['ms_per_image'] = 1000 * statistics.median(samples[name])
        if 'uniform' in cfgs and name != 'uniform':
            # each round's two calls ran the same image side by side
            out[name]['ratio_to_uniform_quartiles'] = paired_ratio_quartiles(
                samples[name], samples['uniform'])
    return out


def row_iters(methods: Dict[str, Row], method: str, base_iters: int,
              ratios: Dict[str, dict]) -> int:
    """The training iterations of row ``method``: ``base_iters`` times its
    factor, or for a matched row (``iters='matched'``) times the measured
    ratio of ZoomDet's train step over its ``matched_from`` row's
    (``ratios[matched_from]['ratio']``, :func:`measure_train_ratio`), so
    that it trains for ZoomDet's time; at least 1."""
    row = methods[method]
    factor = row.iters
    if factor == 'matched':
        factor = ratios[row.matched_from]['ratio']
    return max(1, round(base_iters * factor))


def train_compute(methods: Dict[str, Row], method: str,
                  iters_of: Callable[[str], int],
                  ratios: Dict[str, dict]) -> float:
    """``method``'s training compute as a multiple of ZoomDet's: the
    iterations of the row that trains its weights times that row's train
    step, over ZoomDet's (``ratios[base]['ratio']``: ZoomDet's step over
    the base row's, the two timed in alternating order)."""
    trained = methods[method].weights_of or method
    base = timed_base(methods, trained)
    step = 1.0 if base == MATCHED_TO else 1.0 / ratios[base]['ratio']
    return iters_of(trained) * step / iters_of(MATCHED_TO)
