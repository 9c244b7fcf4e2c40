"""A row's config as the benchmark runs it: its data, canvas, split and
schedule, and FOVEA's KDE prior where a row needs one.

Everything set here is part of the config's ``pretty_text``, and so of the
run's cache key (:mod:`zoomdet_mm.benchmark.keys`).
"""
import copy
import os
import os.path as osp
from typing import Callable, Optional, Tuple

from mmengine.config import Config

from ..apis.kde_prior import write_kde_prior
from .keys import kde_prior_file

#: Warm-up iterations of the stretched schedule (at most a quarter).
WARMUP_ITERS = 50


def _pipelines(cfg: Config) -> list:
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


def set_kde_prior(cfg: Config, out_dir: str,
                  log: Callable[[str], None] = print) -> None:
    """A ``KDEGenerator`` that tests on the dataset prior and names none
    gets FOVEA's KDE-SD of the training boxes, written once under
    ``out_dir`` (:func:`zoomdet_mm.apis.kde_prior.write_kde_prior`) with
    its bandwidth, amplitude and lattice (the synthetic source is the full
    frame: no resize)."""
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
    path = kde_prior_file(out_dir, bandwidth, amplitude, lattice)
    if not osp.isfile(path):
        log(f'writing the KDE prior of {ann} to {path}')
        write_kde_prior(ann, path, bandwidth=bandwidth, amplitude=amplitude,
                        lattice=(int(lattice[0]), int(lattice[1])),
                        picture=path[:-5] + '.png')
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


def split_of(cfg: Config) -> str:
    """The split a benchmark config scores (``test`` or ``val``)."""
    return osp.basename(cfg.test_dataloader.dataset.ann_file)[:-5]
