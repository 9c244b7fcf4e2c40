"""The synthetic drone benchmark: uniform vs ZoomDet, through mmdet's Runner.

Every row (a config) is trained from scratch with the same seed, canvas,
batch and data order, starting from the same initial detector (the zoom
modules draw from a random stream of their own), and is scored once, at the
end, by ``CocoMetric`` and ``ZoomRatioMetric`` on the held-out **test**
split. Choices are made on val (``--split val``); the test split is for
reporting only.

Rows (:data:`METHODS`):

- ``uniform``: mmdet's plain ``Resize`` of each frame to the canvas;
- ``uniform-matched``: the same, given as many more iterations as a ZoomDet
  training step measurably costs more: before training, the two configs'
  train steps (data loading included) are timed on real batches in
  alternating order (A B B A ...), and the ratio of the medians scales the
  iterations (``compute_match.json``);
- ``zoomdet``: the learned zoom, the same canvas sampled from the full frame;
- ``random-warp``: the control of the learned zoom: random smooth warps in
  training (boxes moved by the same transform), the identity at test. What
  ZoomDet adds beyond it is the magnification's, not the augmentation's;
- ``uniform-hires`` (not run by default: 4x the pixels): the uniform
  detector on a 2x canvas, the reference of what the zoom should recover;
- the paper's comparison samplers (not run by default:
  ``--methods`` :data:`GENERATOR_METHODS`), each ZoomDet's config with
  another zoom generator: ``saliency`` (Recasens et al.: a learned
  saliency and the Gaussian attraction), ``fovea-lkde`` / ``fovea-kde``
  (FOVEA: the KDE saliency of the jittered GT in training, of the
  training set's boxes at test, learned or fixed bandwidth and
  amplitude), ``lzu`` (LZU: the Saliency zoom, the backbone's features
  unzoomed, boxes in the uniform space), ``fovea-original`` (FOVEA's LKDE
  trained as its authors do, in the original space: ``FoveaFCOSHead``). The KDE prior of the training
  boxes (``kde_prior_train.json``) is written under ``--out`` first;
- ``fovea-two-pass`` (not run by default): ``fovea-lkde``'s checkpoints
  tested in FOVEA's two-pass mode (``TwoPassZoomDetector``: the first
  pass's detections make the second pass's KDE), no training of its own;
- ``saliency-matched`` (not run by default): the ``saliency`` row with
  its iterations scaled by the measured ZoomDet / Saliency train-step
  ratio (``compute_match_saliency.json``), the comparison at equal compute;
- ``zoomdet-rb`` (not run by default): ZoomDet-rb, the zoom read off the
  backbone's own stride-8 level by one convolution and applied to the
  features of the uniform canvas (``FeatureZoomBackbone``).

Every other row that trains a config of its own has its train step timed
against ZoomDet's the same way (``compute_match_<row>.json``); the table's
*train compute* is a row's iterations times its step, as a multiple of
ZoomDet's. (Each run's own median step, *in-run s/iter*, does not compare
rows: runs made at different times meet the machine at different speeds.)

After training, every row's cost is measured on its final checkpoint, in
one run, in alternating order (``cost.json``): FLOPs, and inference
milliseconds per test image end to end as a user meets them (JPEG decode,
pipeline, model, and for ZoomDet the zoom and the unwarp).

The benchmark is resumable: each (row, seed) run writes ``result.json``
into its work dir, and a later call with the same settings reuses it, so
seeds or rows can be added one call at a time. Writes, under ``--out``:
``results.json`` (every setting, run, cost and mean / std / min / max per
row), ``results.md``, ``pictures/*.png`` (``--pictures N``: per test frame,
the GT and every row's predictions on the densest cluster, and every
zooming row's canvas with the warped GT and its magnification map), and the
runs' mmengine work dirs (log, config dump, final checkpoint).

Examples::

    python tools/synthetic_benchmark.py                      # make benchmark
    python tools/synthetic_benchmark.py --seeds 0 1 2 3      # one more seed
    python tools/synthetic_benchmark.py --methods uniform-hires
    python tools/synthetic_benchmark.py --split val --seeds 0 \\
        --methods zoomdet --out outputs/ablation/smooth \\
        --cfg-options model.data_preprocessor.offset_net.smoothing=1.0
    python tools/demo.py    # one seed, two rows, pictures (make demo)
"""
import argparse
import copy
import hashlib
import json
import os
import os.path as osp
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import cv2
import numpy as np
import torch
from mmengine.config import Config, DictAction
from mmengine.dataset import pseudo_collate
from mmengine.optim import build_optim_wrapper
from mmengine.registry import init_default_scope
from mmengine.runner import Runner, load_checkpoint

import zoomdet_mm
from mmdet.registry import DATASETS, MODELS
from zoomdet_mm.apis import (allocator_settings, count_flops,
                             paired_ratio_quartiles, round_robin_samples)
from zoomdet_mm.datasets import SyntheticDroneSpec, make_synthetic_drone
from zoomdet_mm.engine.box_warp import unwrap_detector, zoom_preprocessor
from zoomdet_mm.models import TwoPassZoomDetector
from zoomdet_mm.structures import ZoomGrid
from zoomdet_mm.visualization import (crop, densest_window, draw_boxes,
                                     heat_map_with_bar, panel_grid)
from zoomdet_mm.visualization.panels import tensor_to_image

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
CONFIGS = osp.join(ROOT, 'configs', 'synthetic')
sys.path.insert(0, osp.join(osp.dirname(osp.abspath(__file__)), 'analysis'))
import kde_prior  # noqa: E402  (tools/analysis/kde_prior.py)


@dataclass(frozen=True)
class Row:
    """A row of the comparison.

    Args:
        config: its config file.
        iters: its iterations as a multiple of ``--iters``, or
            ``'matched'``: ``--iters`` times the measured train-step time
            ratio of ZoomDet over ``matched_from``.
        canvas: its canvas as a multiple of ``--canvas``.
        weights_of: a row whose training this one shares (its config
            trains exactly as that row's): it is only tested, with that
            row's final checkpoint of the same seed.
        matched_from: with ``iters='matched'``: the row whose train step
            is timed against ZoomDet's (this row's config trains as it).
    """
    config: str
    iters: Union[float, str] = 1.0
    canvas: float = 1.0
    weights_of: Optional[str] = None
    matched_from: str = 'uniform'


def _config(name: str) -> str:
    return osp.join(CONFIGS, f'fcos_r18-slim_{name}_synthetic-drone.py')


#: The rows, in table order.
METHODS: Dict[str, Row] = {
    'uniform': Row(_config('uniform_512x384')),
    'uniform-matched': Row(_config('uniform_512x384'), iters='matched'),
    'zoomdet': Row(_config('zoomdet_512x384')),
    'random-warp': Row(_config('random-warp_512x384')),
    'uniform-hires': Row(_config('uniform_1024x768'), canvas=2.0),
    'saliency': Row(_config('saliency_512x384')),
    'fovea-lkde': Row(_config('fovea-lkde_512x384')),
    'fovea-kde': Row(_config('fovea-kde_512x384')),
    'lzu': Row(_config('lzu_512x384')),
    'fovea-original': Row(_config('fovea-original_512x384')),
    'zoomdet-rb': Row(_config('zoomdet-rb_512x384')),
    'fovea-two-pass': Row(_config('fovea-two-pass_512x384'),
                          weights_of='fovea-lkde'),
    'saliency-matched': Row(_config('saliency_512x384'), iters='matched',
                            matched_from='saliency'),
}
#: The paper's comparison samplers, as zoom generators (issue #11).
GENERATOR_METHODS = ('saliency', 'fovea-lkde', 'fovea-kde', 'lzu',
                     'fovea-original', 'fovea-two-pass', 'saliency-matched')
#: What ``make benchmark`` runs (``uniform-hires`` costs about as much as
#: the other rows together: ``--methods uniform-hires`` adds it).
DEFAULT_METHODS = ('uniform', 'uniform-matched', 'zoomdet', 'random-warp')
#: The row timed against ``uniform`` for ``uniform-matched``.
MATCHED_TO = 'zoomdet'
#: Reported columns: (name, key in the Runner's metrics, scale).
COLUMNS: Tuple[Tuple[str, str, float], ...] = (
    ('AP', 'coco/bbox_mAP', 100.0), ('AP50', 'coco/bbox_mAP_50', 100.0),
    ('AP75', 'coco/bbox_mAP_75', 100.0), ('AP_s', 'coco/bbox_mAP_s', 100.0),
    ('AP_m', 'coco/bbox_mAP_m', 100.0), ('AP_vt', 'dense/AP_vt', 100.0),
    ('AP_t', 'dense/AP_t', 100.0), ('ZR_s', 'zoom/ZR_s', 1.0),
    ('ZR_m', 'zoom/ZR_m', 1.0), ('ZRbox_s', 'zoom/ZRbox_s', 1.0))
WARMUP_ITERS = 50
#: Iterations left out of the seconds-per-iteration median (start-up).
TIMING_SKIP = 10
#: Bumped when a run's protocol changes: older result.json files are
#: then trained again instead of reused.
PROTOCOL_VERSION = 2


class Clock:
    """Prints what is happening with the time since the start."""

    def __init__(self) -> None:
        self.start = time.time()

    def __call__(self, message: str) -> None:
        minutes, seconds = divmod(int(time.time() - self.start), 60)
        print(f'[{minutes:02d}:{seconds:02d}] {message}', flush=True)


# ----------------------------------------------------------------------
# configs
# ----------------------------------------------------------------------
def _pipelines(cfg: Config) -> List[list]:
    return [cfg[key].dataset.pipeline for key in (
        'train_dataloader', 'val_dataloader', 'test_dataloader')]


def set_canvas(cfg: Config, canvas: Tuple[int, int],
               source: Tuple[int, int]) -> None:
    """Point every ``Resize`` / ``ZoomResize`` at the ``(w, h)`` canvas and
    every ``ZoomResize`` at the ``(w, h)`` source."""
    for pipeline in _pipelines(cfg):
        for transform in pipeline:
            if transform['type'] in ('Resize', 'ZoomResize'):
                transform['scale'] = tuple(canvas)
            if transform['type'] == 'ZoomResize':
                transform['max_source_scale'] = tuple(source)


def set_split(cfg: Config, split: str) -> None:
    """Score on ``split``: the config's test split, or its val split (the
    val dataloader and evaluator become the test ones)."""
    if split == 'val':
        cfg.test_dataloader = copy.deepcopy(cfg.val_dataloader)
        cfg.test_evaluator = copy.deepcopy(cfg.val_evaluator)
    ann = cfg.test_dataloader.dataset.ann_file
    if not ann.endswith(f'{split}.json'):
        raise ValueError(f'the config scores {ann}, not the {split} split: '
                         'inherit configs/synthetic/_base_/synthetic_drone.py')


def split_dataset(cfg: Config, scored: str, split: str) -> dict:
    """The test dataset config of a benchmark config (scoring ``scored``),
    reading ``split`` instead (the synthetic layout: ``annotations/
    <split>.json``, images under ``<split>/``)."""
    dataset = copy.deepcopy(cfg.test_dataloader.dataset)
    if split != scored:
        dataset.ann_file = dataset.ann_file.replace(f'{scored}.json',
                                                    f'{split}.json')
        dataset.data_prefix = dict(img=f'{split}/')
    return dataset


def set_kde_prior(cfg: Config, out_dir: str, clock: 'Clock') -> None:
    """A ``KDEGenerator`` that tests on the dataset prior and names none
    gets FOVEA's KDE-SD of the training boxes, written once under
    ``out_dir`` by ``tools/analysis/kde_prior.py`` with its bandwidth,
    amplitude and lattice (the synthetic source is the full frame: no
    resize)."""
    # TwoPassZoomDetector: the inner detector's
    model = cfg.model.get('detector', cfg.model)
    generator = model.data_preprocessor.get('zoom_generator') or {}
    if generator.get('type') != 'KDEGenerator' or generator.get(
            'test_saliency', 'prior') != 'prior' or generator.get('prior'):
        return
    bandwidth = float(generator.get('bandwidth', 64.0))
    amplitude = float(generator.get('amplitude', 1.0))
    lattice = tuple(generator.get('lattice', (31, 51)))
    train = cfg.train_dataloader.dataset
    ann = osp.join(train.data_root, train.ann_file)
    path = osp.join(out_dir, f'kde_prior_train_bw{bandwidth:g}_a'
                    f'{amplitude:g}_{lattice[0]}x{lattice[1]}.json')
    if not osp.isfile(path):
        clock(f'writing the KDE prior of {ann} to {path}')
        kde_prior.main([ann, path, '--bandwidth', str(bandwidth),
                        '--amplitude', str(amplitude), '--lattice',
                        str(lattice[0]), str(lattice[1]), '--picture',
                        path[:-5] + '.png'])
    generator.prior = osp.abspath(path)


def set_schedule(cfg: Config, iters: int, seed: int, work_dir: str,
                 log_interval: int) -> None:
    """``iters`` training iterations (the config's warm-up and cosine decay,
    stretched to them), no validation during training (the benchmark tests
    once, at the end), one checkpoint at the end, ``seed`` for weights, data
    order and augmentation."""
    if iters < 1:
        raise ValueError(f'--iters must be >= 1, got {iters}')
    kinds = [s['type'] for s in cfg.param_scheduler]
    if kinds != ['LinearLR', 'CosineAnnealingLR']:
        raise ValueError(
            'the benchmark stretches a LinearLR warm-up + CosineAnnealingLR '
            'schedule (configs/synthetic/_base_/schedule_cpu.py) to --iters; '
            f'this config has {kinds}: inherit that schedule')
    warmup = min(WARMUP_ITERS, max(iters // 4, 1))
    cfg.param_scheduler[0].update(begin=0, end=warmup)
    cfg.param_scheduler[1].update(begin=warmup, end=max(iters, warmup + 1))
    cfg.train_cfg.max_iters = iters
    cfg.train_cfg.pop('val_interval', None)
    # IterBasedTrainLoop validates at its last iteration whatever the
    # interval: without a val loop the evaluation runs once, in test()
    cfg.val_cfg = cfg.val_dataloader = cfg.val_evaluator = None
    cfg.default_hooks.checkpoint.update(interval=iters, by_epoch=False)
    cfg.default_hooks.logger.interval = log_interval
    cfg.randomness = dict(seed=seed, deterministic=False)
    cfg.work_dir = work_dir
    # one mmengine visualizer per run: they are global instances by name
    cfg.visualizer.name = f'visualizer_{osp.basename(work_dir)}'


def load_config(config: str, data_root: str, canvas: Tuple[int, int],
                source: Tuple[int, int], iters: int, seed: int,
                work_dir: str, log_interval: int = 50, split: str = 'test',
                options: Optional[dict] = None) -> Config:
    """A row's config, with the benchmark's data, canvas, split and
    schedule, then ``options`` (``--cfg-options``) on top."""
    # the configs read their data root from this variable when parsed
    saved = os.environ.get('SYNTHETIC_DRONE_ROOT')
    os.environ['SYNTHETIC_DRONE_ROOT'] = data_root.rstrip('/') + '/'
    try:
        cfg = Config.fromfile(config)
    finally:
        if saved is None:
            del os.environ['SYNTHETIC_DRONE_ROOT']
        else:
            os.environ['SYNTHETIC_DRONE_ROOT'] = saved
    set_canvas(cfg, canvas, source)
    set_split(cfg, split)
    set_schedule(cfg, iters, seed, work_dir, log_interval)
    if options:
        cfg.merge_from_dict(options)
    return cfg


def run_key(cfg: Config, data: dict) -> str:
    """What a run's result depends on: its whole config and the data."""
    text = json.dumps(dict(protocol=PROTOCOL_VERSION, config=cfg.pretty_text,
                           data=data), sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()


# ----------------------------------------------------------------------
# runs
# ----------------------------------------------------------------------
def seconds_per_iter(runner: Runner) -> float:
    """Median wall time of a training iteration (data + step), from the
    Runner's own ``IterTimerHook`` records."""
    times = runner.message_hub.get_scalar('train/time').data[0]
    times = times[TIMING_SKIP:] if len(times) > 2 * TIMING_SKIP else times
    return float(np.median(times))


def run_one(name: str, cfg: Config, key: str, clock: Clock) -> dict:
    """Train and test one config, or reuse its finished run (same key)."""
    path = osp.join(cfg.work_dir, 'result.json')
    if osp.isfile(path):
        with open(path) as f:
            done = json.load(f)
        if done.get('key') == key:
            clock(f'{name} seed {done["seed"]}: reusing {path}')
            return done
        clock(f'{name}: {path} has other settings; training again')
    runner = Runner.from_cfg(cfg)
    clock(f'training {name} (seed {cfg.randomness.seed}): '
          f'{cfg.train_cfg.max_iters} iterations, work dir {cfg.work_dir}')
    start = time.time()
    runner.train()
    train_s = time.time() - start
    split = osp.basename(cfg.test_dataloader.dataset.ann_file)[:-5]
    clock(f'testing {name} on the {split} split')
    metrics = runner.test()
    row = dict(method=name, seed=cfg.randomness.seed, split=split,
               iters=cfg.train_cfg.max_iters,
               warmup_iters=cfg.param_scheduler[0]['end'],
               s_per_iter=seconds_per_iter(runner), train_s=train_s,
               metrics={k: float(v) for k, v in metrics.items()},
               checkpoint=osp.join(cfg.work_dir,
                                   f'iter_{cfg.train_cfg.max_iters}.pth'),
               key=key)
    with open(path, 'w') as f:
        json.dump(row, f, indent=2)
    clock(f'{name} seed {row["seed"]}: ' + ', '.join(
        f'{c} {_value(row, k, s):.2f}' for c, k, s in COLUMNS)
        + f', {row["s_per_iter"]:.2f} s/iter')
    return row


def test_one(name: str, cfg: Config, key: str, trained: dict,
             clock: Clock) -> dict:
    """Test one config with the checkpoint of another row's run
    (``trained``: its ``run_one`` result), or reuse its finished test."""
    path = osp.join(cfg.work_dir, 'result.json')
    if osp.isfile(path):
        with open(path) as f:
            done = json.load(f)
        if done.get('key') == key:
            clock(f'{name} seed {done["seed"]}: reusing {path}')
            return done
    cfg.load_from = trained['checkpoint']
    clock(f'testing {name} (seed {cfg.randomness.seed}) with the weights of '
          f'{trained["method"]}: {trained["checkpoint"]}')
    metrics = Runner.from_cfg(cfg).test()
    row = dict(trained, method=name, weights_of=trained['method'],
               metrics={k: float(v) for k, v in metrics.items()}, key=key)
    os.makedirs(cfg.work_dir, exist_ok=True)
    with open(path, 'w') as f:
        json.dump(row, f, indent=2)
    clock(f'{name} seed {row["seed"]}: ' + ', '.join(
        f'{c} {_value(row, k, s):.2f}' for c, k, s in COLUMNS))
    return row


def _value(row: dict, key: str, scale: float) -> float:
    value = row['metrics'].get(key, -1.0)
    return value * scale if value >= 0 else value


# ----------------------------------------------------------------------
# cost: train-step ratio before training, FLOPs and latency after
# ----------------------------------------------------------------------
def build_model(cfg: Config, checkpoint: Optional[str] = None,
                keep_grid: bool = True):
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
        zoomdet_mm.attach(model, keep_grid=keep_grid)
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
                        clock: Clock) -> Dict[str, object]:
    """Median train-step seconds of each config, timed in alternating
    order; ``ratio`` = second / first (of the medians), and
    ``ratio_quartiles``, those of the ratios of the steps run side by side
    (the timing's own spread)."""
    names = list(cfgs)
    clock(f'timing train steps of {names}, alternating, {steps} each')
    samples = round_robin_samples(
        {n: train_step(c) for n, c in cfgs.items()}, steps, warmup=warmup)
    times = {n: statistics.median(v) for n, v in samples.items()}
    out: Dict[str, object] = {f'{n}_s': times[n] for n in names}
    out['ratio'] = times[names[1]] / times[names[0]]
    out['ratio_quartiles'] = paired_ratio_quartiles(samples[names[1]],
                                                    samples[names[0]])
    clock('train step: ' + ', '.join(f'{n} {times[n]:.3f} s' for n in names)
          + f', ratio {out["ratio"]:.3f} (paired quartiles '
          + ' / '.join(f'{q:.3f}' for q in out['ratio_quartiles']) + ')')
    return out


def measure_cost(cfgs: Dict[str, Config], checkpoints: Dict[str, str],
                 images: int, clock: Clock) -> Dict[str, dict]:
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

    clock(f'timing inference of {list(cfgs)} on {count} test images')
    with torch.no_grad():
        samples = round_robin_samples({n: infer(n) for n in cfgs}, count)
    for name in cfgs:
        out[name]['ms_per_image'] = 1000 * statistics.median(samples[name])
        if 'uniform' in cfgs and name != 'uniform':
            # each round's two calls ran the same image side by side
            out[name]['ratio_to_uniform_quartiles'] = paired_ratio_quartiles(
                samples[name], samples['uniform'])
    return out


def cached(path: str, key: str, compute: Callable[[], dict],
           refresh: bool = False) -> dict:
    """``compute()``, stored in ``path`` with ``key``; reused while the key
    is the same, unless ``refresh``."""
    if osp.isfile(path) and not refresh:
        with open(path) as f:
            stored = json.load(f)
        if stored.get('key') == key:
            return stored['value']
    value = compute()
    with open(path, 'w') as f:
        json.dump(dict(key=key, value=value), f, indent=2)
    return value


def timed_base(methods: Dict[str, Row], method: str) -> str:
    """The row whose train step stands for ``method``'s: itself, the row
    it is matched from, or the row whose weights it tests."""
    row = methods[method]
    if row.weights_of is not None:
        return timed_base(methods, row.weights_of)
    return row.matched_from if row.iters == 'matched' else method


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


# ----------------------------------------------------------------------
# summary
# ----------------------------------------------------------------------
def summarize(rows: Sequence[dict], methods: Sequence[str],
              cost: Optional[Dict[str, dict]] = None,
              compute: Optional[Dict[str, float]] = None) -> dict:
    """Per method and column: mean, std (0 for one seed), min, max; the
    row's cost where measured, and its ``train_compute`` (a multiple of
    ZoomDet's, :func:`train_compute`) where given."""
    summary = {}
    for method in methods:
        mine = [r for r in rows if r['method'] == method]
        if not mine:
            continue
        columns = {c: [_value(r, key, scale) for r in mine]
                   for c, key, scale in COLUMNS}
        columns['s/iter'] = [r['s_per_iter'] for r in mine]
        summary[method] = {
            c: dict(mean=statistics.fmean(v),
                    std=statistics.stdev(v) if len(v) > 1 else 0.0,
                    min=min(v), max=max(v))
            for c, v in columns.items()}
        summary[method]['seeds'] = [r['seed'] for r in mine]
        summary[method]['iters'] = mine[0]['iters']
        if cost and method in cost:
            summary[method]['cost'] = cost[method]
        if compute and method in compute:
            summary[method]['train_compute'] = compute[method]
    return summary


#: The issue's goals for ZoomDet: (text, row compared with (None: an
#: absolute bound), column, bound, whether ``>=``).
GOALS = (
    ('AP_s vs uniform-matched', 'uniform-matched', 'AP_s', 4.0, True),
    ('AP vs uniform-matched', 'uniform-matched', 'AP', 2.0, True),
    ('AP_s vs random-warp', 'random-warp', 'AP_s', 3.0, True),
    ('AP75 vs uniform', 'uniform', 'AP75', 0.0, True),
    ('AP_m vs uniform', 'uniform', 'AP_m', -2.0, True),
    ('ZR_s', None, 'ZR_s', 1.5, True),
    *((f'AP_s vs {m}', m, 'AP_s', 2.0, True) for m in GENERATOR_METHODS),
)


def _quartiles(values: Optional[Sequence[float]]) -> str:
    if not values:
        return ''
    return (' (paired quartiles ' + ' / '.join(f'{q:.3f}' for q in values)
            + ')')


def goal_check(summary: dict, train_step: Optional[dict] = None
               ) -> List[str]:
    """One line per goal that the measured rows can decide (``train_step``:
    ``measure_train_ratio``'s result for uniform and ZoomDet)."""
    if 'zoomdet' not in summary:
        return []
    zoom, lines = summary['zoomdet'], []
    for text, other, column, bound, at_least in GOALS:
        if other is not None and other not in summary:
            continue
        value = zoom[column]['mean'] - (
            summary[other][column]['mean'] if other else 0.0)
        met = value >= bound if at_least else value <= bound
        sign = '+' if other else ''
        line = (f'{text}: {value:{sign}.2f} (goal >= {bound:{sign}.2f})'
                f': {"met" if met else "NOT met"}')
        if other is not None and 'train_compute' in summary[other]:
            line += (f' ({other} trained with '
                     f"{summary[other]['train_compute']:.2f}x ZoomDet's "
                     'compute)')
        lines.append(line)
    if train_step is not None:
        ratio = train_step['ratio']
        lines.append(f'train-step ratio zoomdet / uniform: {ratio:.3f}'
                     f' (goal <= 1.15): '
                     f'{"met" if ratio <= 1.15 else "NOT met"}'
                     + _quartiles(train_step.get('ratio_quartiles')))
    cost = {m: s['cost'] for m, s in summary.items() if 'cost' in s}
    if 'uniform' in cost and 'zoomdet' in cost:
        ratio = (cost['zoomdet']['ms_per_image']
                 / cost['uniform']['ms_per_image'])
        lines.append(f'inference ratio zoomdet / uniform (end to end): '
                     f'{ratio:.3f} (goal <= 1.20): '
                     f'{"met" if ratio <= 1.2 else "NOT met"}'
                     + _quartiles(cost['zoomdet'].get(
                         'ratio_to_uniform_quartiles')))
    return lines


def _cost_cells(columns: dict) -> List[str]:
    cost = columns.get('cost')
    if cost is None:
        return ['', '']
    return [f"{cost['flops'] / 1e9:.2f}", f"{cost['ms_per_image']:.0f}"]


def markdown(summary: dict, rows: Sequence[dict], settings: dict) -> str:
    names = [c for c, _, _ in COLUMNS] + ['s/iter']
    split = settings['split']
    lines = [f'# Synthetic drone benchmark, scored on the {split} split', '',
             f"{len(settings['seeds'])} seed(s) {settings['seeds']}, "
             f"{settings['iters']} iterations (x the row's factor) of batch "
             f"{settings['batch_size']}, canvas {settings['canvas']} from "
             f"frames {settings['frame_size']}; machine: "
             f"{settings['machine']}.", '',
             'Mean ± std over seeds (std 0 for one seed); AP in points. '
             'GFLOPs and ms/image (end to end: decode, pipeline, model, '
             'unwarp; the rows alternating) are measured on the first '
             "seed's checkpoints. *train compute*: the row's iterations "
             "times its train step, as a multiple of ZoomDet's, the two "
             'steps timed in alternating order before training. *in-run '
             "s/iter* is each run's own median step: runs made at "
             "different times meet the machine at different speeds, so it "
             'does not compare rows.', '',
             '| method | iters | train compute | ' + ' | '.join(
                 c if c != 's/iter' else 'in-run s/iter' for c in names)
             + ' | GFLOPs | ms/image |',
             '|---' * (len(names) + 5) + '|']
    for method, columns in summary.items():
        cells = [f"{columns[c]['mean']:.2f} ± {columns[c]['std']:.2f}"
                 for c in names]
        compute = columns.get('train_compute')
        lines.append(f"| {method} | {columns['iters']} | "
                     + ('' if compute is None else f'{compute:.2f}x')
                     + ' | ' + ' | '.join(cells + _cost_cells(columns))
                     + ' |')
    lines += ['', *[f'- {g}' for g in goal_check(
        summary, settings.get('train_step'))], '',
        '## Runs', '', '| method | seed | ' + ' | '.join(names) + ' |',
        '|---' * (len(names) + 2) + '|']
    for r in rows:
        cells = [f'{_value(r, key, scale):.2f}' for _, key, scale in COLUMNS]
        cells.append(f"{r['s_per_iter']:.3f}")
        lines.append(f"| {r['method']} | {r['seed']} | " + ' | '.join(cells)
                     + ' |')
    lines += ['', '## Settings', '', '```json',
              json.dumps(settings, indent=2), '```', '']
    return '\n'.join(lines)


def console_table(summary: dict) -> str:
    names = [c for c, _, _ in COLUMNS] + ['s/iter']
    head = f'{"method":16s}' + ''.join(f'{n:>13s}' for n in names)
    lines = [head, '-' * len(head)]
    for method, columns in summary.items():
        cells = ''.join(
            f"{columns[c]['mean']:7.2f}±{columns[c]['std']:<5.2f}"
            for c in names)
        lines.append(f'{method:16s}{cells}')
    return '\n'.join(lines)


# ----------------------------------------------------------------------
# pictures
# ----------------------------------------------------------------------
#: (w, h) of a panel: readable at screen size, 3 to a row.
PICTURE_CELL = (480, 360)


def draw_pictures(models: Dict[str, Tuple[torch.nn.Module, object]],
                  out_dir: str, count: int, split: str,
                  score_thr: float = 0.3) -> List[str]:
    """PNGs of the first ``count`` frames of the scored split, one grid
    each: the GT and every row's predictions (score >= ``score_thr``) on a
    2x crop of the densest cluster, then per zooming row its canvas with
    the warped GT and its magnification map; their paths."""
    os.makedirs(out_dir, exist_ok=True)
    first_dataset = next(iter(models.values()))[1]
    paths = []
    for index in range(min(count, len(first_dataset))):
        outputs = {}
        for name, (model, dataset) in models.items():
            item = dataset[index]
            with torch.no_grad():
                outputs[name] = (model.test_step(pseudo_collate([item]))[0],
                                 item['inputs'])
        sample = next(iter(outputs.values()))[0]
        image = cv2.imread(sample.img_path)
        gt = sample.gt_instances.bboxes
        gt = (gt.tensor if hasattr(gt, 'tensor') else gt).cpu().numpy()
        window = densest_window(gt, image.shape[:2], (256, 192))
        scale = 2
        panels = [draw_boxes(*crop(image, gt, window, scale), (0, 255, 0))]
        titles = [f'GT ({len(gt)} objects), crop x{scale}']
        for name, (s, _) in outputs.items():
            keep = s.pred_instances.scores >= score_thr
            boxes = s.pred_instances.bboxes[keep].cpu().numpy()
            panels.append(draw_boxes(*crop(image, boxes, window, scale),
                                     (0, 128, 255)))
            titles.append(f'{name}: {int(keep.sum())} boxes >= {score_thr}')
        for name, (s, pixels) in outputs.items():
            if 'zoom_grid' not in s:
                continue
            # LZU: boxes stay uniform; the image's zoom is the feature grid
            grid: ZoomGrid = s.get('zoom_feature_grid', s.zoom_grid)
            sx, sy = s.metainfo['zoom_source_meta']['scale_factor']
            canvas = tensor_to_image(grid.warp(pixels[None].float().to(
                grid.grid.device))[0])
            warped = grid.to_zoomed([torch.from_numpy(
                gt * [sx, sy, sx, sy]).float()])[0]
            panels += [draw_boxes(canvas, warped, (0, 255, 0)),
                       heat_map_with_bar(grid.pixel_magnification(0),
                                         vmin=0.0, vmax=3.0,
                                         label='magnification (x uniform)',
                                         size=PICTURE_CELL)]
            titles += [f'{name}: canvas + warped GT',
                       f'{name}: magnification (0-3x)']
        path = osp.join(out_dir, f'{split}_{index:03d}.png')
        cv2.imwrite(path, panel_grid(panels, titles, columns=3,
                                      cell=PICTURE_CELL))
        paths.append(path)
    return paths


# ----------------------------------------------------------------------
def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    parser.add_argument('--out', default='outputs/benchmark')
    parser.add_argument('--data', default='data/synthetic_drone',
                        help='dataset folder (generated when missing)')
    parser.add_argument('--data-seed', type=int, default=0)
    spec = SyntheticDroneSpec()
    parser.add_argument('--num-train', type=int, default=spec.num_train)
    parser.add_argument('--num-val', type=int, default=spec.num_val)
    parser.add_argument('--num-test', type=int, default=spec.num_test)
    parser.add_argument('--frame-size', type=int, nargs=2,
                        default=(spec.width, spec.height), metavar=('W', 'H'))
    parser.add_argument('--canvas', type=int, nargs=2, default=(512, 384),
                        metavar=('W', 'H'), help='the detector input')
    parser.add_argument('--split', choices=('test', 'val'), default='test',
                        help='the split scored: test reports, val chooses')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--iters', type=int, default=600,
                        help='iterations of a row with factor 1')
    parser.add_argument('--methods', nargs='+', default=list(DEFAULT_METHODS),
                        help=f'rows to run, of {list(METHODS)} and --method')
    parser.add_argument('--method', action='append', default=[],
                        metavar='NAME=CONFIG', help='an extra row')
    parser.add_argument('--timing-steps', type=int, default=40,
                        help='timed train steps per config for '
                        'uniform-matched (alternating)')
    parser.add_argument('--timing-images', type=int, default=48,
                        help='test images timed per row for ms/image')
    parser.add_argument('--retime', action='store_true',
                        help='time again instead of reusing the stored '
                        'timings (compute_match*.json, cost.json), whose '
                        'keys see the configs and the data but not the '
                        'code: after a change that makes a row faster')
    parser.add_argument('--pictures', type=int, default=3,
                        help='frames to draw (0: none)')
    parser.add_argument('--picture-split', choices=('test', 'val'),
                        default=None, help='the split whose frames are '
                        'drawn (default: the scored one)')
    parser.add_argument('--log-interval', type=int, default=50)
    parser.add_argument('--cfg-options', nargs='+', action=DictAction,
                        default={}, help='key=value overrides of every '
                        "row's config, as in mmdet's tools/train.py")
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None,
         title: str = 'synthetic drone benchmark') -> dict:
    args = parse_args(argv)
    methods = dict(METHODS)
    for item in args.method:
        name, sep, config = item.partition('=')
        if not sep or not osp.isfile(config):
            raise SystemExit(f'--method needs NAME=CONFIG with an existing '
                             f'config file, got {item!r}')
        methods[name] = Row(config)
        if name not in args.methods:
            args.methods.append(name)
    unknown = [m for m in args.methods if m not in methods]
    if unknown:
        raise SystemExit(f'unknown --methods {unknown}: choose from '
                         f'{list(methods)} or add one with --method '
                         'NAME=CONFIG')
    clock = Clock()
    clock(f'{title}: {args.methods} x seeds {args.seeds}, {args.iters} '
          f'iterations, canvas {tuple(args.canvas)}, scored on the '
          f'{args.split} split')
    spec = SyntheticDroneSpec(num_train=args.num_train, num_val=args.num_val,
                              num_test=args.num_test,
                              width=args.frame_size[0],
                              height=args.frame_size[1])
    manifest = make_synthetic_drone(args.data, seed=args.data_seed,
                                    spec=spec)
    data = dict(folder=osp.abspath(args.data), seed=args.data_seed,
                counts=manifest['counts'],
                generator_version=manifest['generator_version'])
    clock(f'data ready in {args.data}')
    os.makedirs(args.out, exist_ok=True)

    def config_of(method: str, seed: int, iters: int) -> Config:
        row = methods[method]
        canvas = tuple(int(round(c * row.canvas)) for c in args.canvas)
        cfg = load_config(row.config, args.data, canvas,
                          tuple(args.frame_size), iters, seed,
                          osp.join(args.out, f'{method}_seed{seed}'),
                          args.log_interval, args.split, args.cfg_options)
        set_kde_prior(cfg, args.out, clock)
        return cfg

    # the train-step ratio of ZoomDet over every row that trains a config
    # of its own (uniform: compute_match.json): the matched rows'
    # iterations, and every row's train compute
    ratios: Dict[str, dict] = {}
    for base in dict.fromkeys(timed_base(methods, m) for m in args.methods):
        if base == MATCHED_TO:
            continue
        pair = {n: config_of(n, args.seeds[0], args.iters)
                for n in (base, MATCHED_TO)}
        ratios[base] = cached(
            osp.join(args.out, 'compute_match.json' if base == 'uniform'
                     else f'compute_match_{base}.json'),
            run_key(pair[MATCHED_TO], dict(uniform=run_key(
                pair[base], data), steps=args.timing_steps)),
            lambda pair=pair: measure_train_ratio(pair, args.timing_steps,
                                                  3, clock),
            refresh=args.retime)
    train_step_cost = ratios.get('uniform')

    def iters_of(method: str) -> int:
        factor = methods[method].iters
        if factor == 'matched':
            factor = ratios[methods[method].matched_from]['ratio']
        return max(1, round(args.iters * factor))

    rows, batch_size = [], None
    final: Dict[str, Tuple[Config, str, str]] = {}
    for seed in args.seeds:
        for method in args.methods:
            cfg = config_of(method, seed, iters_of(method))
            batch_size = cfg.train_dataloader.batch_size
            key = run_key(cfg, data)
            source = methods[method].weights_of
            if source is None:
                row = run_one(method, cfg, key, clock)
            else:
                trained_cfg = config_of(source, seed, iters_of(source))
                trained_key = run_key(trained_cfg, data)
                trained = run_one(source, trained_cfg, trained_key, clock)
                row = test_one(method, cfg, f'{key}-{trained_key}', trained,
                               clock)
            config = methods[method].config
            row['config'] = osp.relpath(config, ROOT) \
                if config.startswith(ROOT) else config
            rows.append(row)
            if seed == args.seeds[0]:
                final[method] = (cfg, row['checkpoint'], key)
    cost = None
    if args.timing_images > 0:
        cost = cached(
            osp.join(args.out, 'cost.json'),
            hashlib.sha1(json.dumps([[m, k] for m, (_, _, k) in
                                     final.items()]).encode()).hexdigest()
            + f'-{args.timing_images}-no-annotations',
            lambda: measure_cost({m: c for m, (c, _, _) in final.items()},
                                 {m: p for m, (_, p, _) in final.items()},
                                 args.timing_images, clock),
            refresh=args.retime)
    compute = {m: train_compute(methods, m, iters_of, ratios)
               for m in args.methods}
    summary = summarize(rows, args.methods, cost, compute)
    settings = dict(
        split=args.split,
        methods={r['method']: {k: r[k] for k in ('config', 'iters',
                                                   'warmup_iters')}
                 for r in rows if r['seed'] == args.seeds[0]},
        seeds=args.seeds, iters=args.iters, batch_size=batch_size,
        train_step=train_step_cost, train_step_ratios=ratios,
        cfg_options=args.cfg_options,
        canvas=list(args.canvas), frame_size=list(args.frame_size),
        data=data, zoomdet_mm=zoomdet_mm.__version__,
        torch=torch.__version__,
        machine=f'{platform.machine()}, {os.cpu_count()} CPUs, '
        f'{"CUDA" if torch.cuda.is_available() else "no GPU"}',
        allocator=allocator_settings(),
        command=' '.join([osp.basename(sys.argv[0]), *sys.argv[1:]]))
    goals = goal_check(summary, train_step_cost)
    results = dict(settings=settings, summary=summary, runs=rows,
                   goals=goals)
    if args.pictures > 0:
        shown = args.picture_split or args.split
        clock(f'drawing {args.pictures} {shown} frames')
        models = {m: (build_model(c, p).eval(),
                      DATASETS.build(split_dataset(c, args.split, shown)))
                  for m, (c, p, _) in final.items()}
        results['pictures'] = draw_pictures(
            models, osp.join(args.out, 'pictures'), args.pictures, shown)
    with open(osp.join(args.out, 'results.json'), 'w') as f:
        json.dump(results, f, indent=2)
    with open(osp.join(args.out, 'results.md'), 'w') as f:
        f.write(markdown(summary, rows, settings))
    print(f'\nscored on the {args.split} split\n' + console_table(summary))
    for line in goals:
        print(line)
    clock(f'done: {osp.join(args.out, "results.md")}, results.json'
          + (', pictures/' if args.pictures > 0 else ''))
    return results


if __name__ == '__main__':
    main()
