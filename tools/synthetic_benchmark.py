"""Uniform vs ZoomDet on the synthetic drone dataset, through mmdet's Runner.

For every seed, every method (a row: a config) is trained from scratch for
the same number of iterations with the same seed, canvas, batch and data
order, then evaluated on the val split with ``CocoMetric`` and
``ZoomRatioMetric``. Writes, under ``--out``:

- ``results.json``: every setting needed to reproduce the runs, every run's
  metrics and seconds per iteration, and per-method mean / std / min / max;
- ``results.md``: the same as tables;
- ``pictures/*.png`` (``--pictures N``): for N val frames, a crop around
  their densest cluster with the GT and both models' predictions, the
  zoomed canvas with the warped GT, and the offset field;
- ``<method>_seed<S>/``: each run's mmengine work dir (log, config dump,
  final checkpoint), so ``tools/test.py`` can re-evaluate it.

Rows are the entries of :data:`METHODS`; ``--method NAME=CONFIG`` adds one
(e.g. a saliency-based baseline) without touching this file.

Examples::

    python tools/synthetic_benchmark.py --seeds 0 1 --iters 800 \\
        --out outputs/benchmark
    python tools/demo.py    # one seed, 600 iterations, pictures (make demo)
"""
import argparse
import json
import os
import os.path as osp
import platform
import statistics
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch
from mmengine.config import Config, DictAction
from mmengine.dataset import pseudo_collate
from mmengine.runner import Runner

import zoomdet_mm
from zoomdet_mm.datasets import SyntheticDroneSpec, make_synthetic_drone
from zoomdet_mm.structures import ZoomGrid
from zoomdet_mm.visualization import (colorize, crop, densest_window,
                                     draw_boxes, side_by_side)
from zoomdet_mm.visualization.panels import displacement_map, tensor_to_image

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
CONFIGS = osp.join(ROOT, 'configs', 'synthetic')
#: The rows of the comparison, in table order: name -> (config file,
#: iterations as a multiple of ``--iters``). ``uniform-long`` is the uniform
#: baseline given 25 % more iterations, about ZoomDet's extra time per step
#: on 2 CPU cores (10-25 %): the compute-matched baseline (the goal check
#: prints the measured time ratio).
METHODS: Dict[str, Tuple[str, float]] = {
    'uniform': (osp.join(
        CONFIGS, 'fcos_r18-slim_uniform_512x384_synthetic-drone.py'), 1.0),
    'zoomdet': (osp.join(
        CONFIGS, 'fcos_r18-slim_zoomdet_512x384_synthetic-drone.py'), 1.0),
    'uniform-long': (osp.join(
        CONFIGS, 'fcos_r18-slim_uniform_512x384_synthetic-drone.py'), 1.25),
}
#: Reported columns: (name, key in the Runner's metrics, scale).
COLUMNS: Tuple[Tuple[str, str, float], ...] = (
    ('AP', 'coco/bbox_mAP', 100.0), ('AP50', 'coco/bbox_mAP_50', 100.0),
    ('AP_s', 'coco/bbox_mAP_s', 100.0), ('AP_m', 'coco/bbox_mAP_m', 100.0),
    ('ZR_s', 'zoom/ZR_s', 1.0), ('ZR_m', 'zoom/ZR_m', 1.0))
WARMUP_ITERS = 50
#: Iterations left out of the seconds-per-iteration median (start-up).
TIMING_SKIP = 10


class Clock:
    """Prints what is happening with the time since the start."""

    def __init__(self) -> None:
        self.start = time.time()

    def elapsed(self) -> float:
        return time.time() - self.start

    def __call__(self, message: str) -> None:
        minutes, seconds = divmod(int(self.elapsed()), 60)
        print(f'[{minutes:02d}:{seconds:02d}] {message}', flush=True)


# ----------------------------------------------------------------------
# configs
# ----------------------------------------------------------------------
def _pipelines(cfg: Config) -> List[list]:
    out = []
    for key in ('train_dataloader', 'val_dataloader', 'test_dataloader'):
        out.append(cfg[key].dataset.pipeline)
    return out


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


def set_schedule(cfg: Config, iters: int, seed: int, work_dir: str,
                 log_interval: int) -> None:
    """``iters`` training iterations (the config's warm-up and cosine decay,
    stretched to them), no validation during training (the benchmark tests
    once, at the end, with the config's val settings as its test settings),
    one checkpoint at the end, ``seed`` for weights, data order and
    augmentation."""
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
                work_dir: str, log_interval: int,
                options: Optional[dict] = None) -> Config:
    """A method's config, with the benchmark's data, canvas and schedule,
    then ``options`` (``--cfg-options``) on top."""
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
    set_schedule(cfg, iters, seed, work_dir, log_interval)
    if options:
        cfg.merge_from_dict(options)
    return cfg


# ----------------------------------------------------------------------
# runs
# ----------------------------------------------------------------------
def seconds_per_iter(runner: Runner) -> float:
    """Median wall time of a training iteration (data + step), from the
    Runner's own ``IterTimerHook`` records."""
    times = runner.message_hub.get_scalar('train/time').data[0]
    times = times[TIMING_SKIP:] if len(times) > 2 * TIMING_SKIP else times
    return float(np.median(times))


def run_one(name: str, cfg: Config, clock: Clock) -> Tuple[dict, Runner]:
    """Train and test one config; its metrics and its (trained) Runner."""
    runner = Runner.from_cfg(cfg)
    clock(f'training {name} (seed {cfg.randomness.seed}): '
          f'{cfg.train_cfg.max_iters} iterations, work dir {cfg.work_dir}')
    start = time.time()
    runner.train()
    train_s = time.time() - start
    clock(f'testing {name} on the val split')
    metrics = runner.test()
    row = dict(method=name, seed=cfg.randomness.seed,
               iters=cfg.train_cfg.max_iters,
               warmup_iters=cfg.param_scheduler[0]['end'],
               s_per_iter=seconds_per_iter(runner), train_s=train_s,
               metrics={k: float(v) for k, v in metrics.items()})
    clock(f'{name} seed {row["seed"]}: ' + ', '.join(
        f'{c} {_value(row, key, scale):.2f}' for c, key, scale in COLUMNS)
        + f', {row["s_per_iter"]:.2f} s/iter')
    return row, runner


def _value(row: dict, key: str, scale: float) -> float:
    value = row['metrics'].get(key, -1.0)
    return value * scale if value >= 0 else value


# ----------------------------------------------------------------------
# summary
# ----------------------------------------------------------------------
def summarize(rows: Sequence[dict], methods: Sequence[str]) -> dict:
    """Per method and column: mean, std (0 for one seed), min, max."""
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
    return summary


def goal_check(summary: dict) -> List[str]:
    """The issue's goals for ZoomDet against the uniform row."""
    if 'uniform' not in summary or 'zoomdet' not in summary:
        return []
    uni, zoom = summary['uniform'], summary['zoomdet']
    gain_s = zoom['AP_s']['mean'] - uni['AP_s']['mean']
    gain = zoom['AP']['mean'] - uni['AP']['mean']
    zr_s = zoom['ZR_s']['mean']
    lines = [
        f'AP_s gain {gain_s:+.2f} (goal >= +3.00): '
        f'{"met" if gain_s >= 3 else "not met"}',
        f'AP gain {gain:+.2f} (goal >= 0): '
        f'{"met" if gain >= 0 else "not met"}',
        f'ZR_s {zr_s:.3f} (goal > 1.30): '
        f'{"met" if zr_s > 1.3 else "not met"}',
    ]
    if 'uniform-long' in summary:
        more = summary['uniform-long']
        factor = METHODS['uniform-long'][1]
        lines.append(
            f"against uniform-long ({factor}x the iterations, "
            f"{more['s/iter']['mean'] * factor / zoom['s/iter']['mean']:.2f}"
            f"x ZoomDet's training time): AP_s "
            f"{zoom['AP_s']['mean'] - more['AP_s']['mean']:+.2f}, AP "
            f"{zoom['AP']['mean'] - more['AP']['mean']:+.2f}")
    return lines


def markdown(summary: dict, rows: Sequence[dict], settings: dict) -> str:
    names = [c for c, _, _ in COLUMNS] + ['s/iter']
    lines = ['# Synthetic drone benchmark: uniform vs ZoomDet', '',
             f"{len(settings['seeds'])} seed(s) {settings['seeds']}, "
             f"{settings['iters']} iterations (x the row's factor, see "
             "Settings) of batch "
             f"{settings['batch_size']}, canvas {settings['canvas']} from "
             f"frames {settings['frame_size']}; machine: "
             f"{settings['machine']}.", '',
             'Mean ± std over seeds (std 0 for one seed); AP in points.', '',
             '| method | ' + ' | '.join(names) + ' |',
             '|---' * (len(names) + 1) + '|']
    for method, columns in summary.items():
        cells = [f"{columns[c]['mean']:.2f} ± {columns[c]['std']:.2f}"
                 for c in names]
        lines.append(f'| {method} | ' + ' | '.join(cells) + ' |')
    lines += ['', *[f'- {g}' for g in goal_check(summary)], '',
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
    head = f'{"method":10s}' + ''.join(f'{n:>14s}' for n in names)
    lines = [head, '-' * len(head)]
    for method, columns in summary.items():
        cells = ''.join(
            f"{columns[c]['mean']:8.2f}±{columns[c]['std']:<5.2f}"
            for c in names)
        lines.append(f'{method:10s}{cells}')
    return '\n'.join(lines)


# ----------------------------------------------------------------------
# pictures
# ----------------------------------------------------------------------
def predict(runner: Runner, index: int):
    """The model's output sample for val frame ``index`` (boxes in
    original-image pixels; ZoomDet's keeps its ``zoom_grid``) and the
    ``(C, H, W)`` image its test pipeline gave (ZoomDet's: the source)."""
    item = runner.test_dataloader.dataset[index]
    runner.model.eval()
    with torch.no_grad():
        sample = runner.model.test_step(pseudo_collate([item]))[0]
    return sample, item['inputs']


def draw_pictures(runners: Dict[str, Runner], out_dir: str, count: int,
                  score_thr: float = 0.3) -> List[str]:
    """PNGs of ``count`` val frames; their paths."""
    os.makedirs(out_dir, exist_ok=True)
    first = next(iter(runners.values()))
    dataset = first.test_dataloader.dataset
    paths = []
    for index in range(min(count, len(dataset))):
        outputs = {n: predict(r, index) for n, r in runners.items()}
        samples = {n: sample for n, (sample, _) in outputs.items()}
        sample = next(iter(samples.values()))
        image = cv2.imread(sample.img_path)
        gt = sample.gt_instances.bboxes
        gt = (gt.tensor if hasattr(gt, 'tensor') else gt).cpu().numpy()
        window = densest_window(gt, image.shape[:2], (256, 192))
        scale = 2
        panels = [draw_boxes(*crop(image, gt, window, scale), (0, 255, 0))]
        titles = [f'GT ({len(gt)} objects), crop x{scale}']
        for name, s in samples.items():
            pred = s.pred_instances
            keep = pred.scores >= score_thr
            boxes = pred.bboxes[keep].cpu().numpy()
            panels.append(draw_boxes(*crop(image, boxes, window, scale),
                                     (0, 128, 255)))
            titles.append(f'{name}: {int(keep.sum())} boxes >= {score_thr}')
        zoomed = [(n, s) for n, s in samples.items() if 'zoom_grid' in s]
        for name, s in zoomed[:1]:
            grid: ZoomGrid = s.zoom_grid
            sx, sy = s.metainfo['zoom_source_meta']['scale_factor']
            pixels = outputs[name][1][None].float()
            canvas = tensor_to_image(grid.warp(pixels.to(
                grid.grid.device))[0])
            warped = grid.to_zoomed([torch.from_numpy(
                gt * [sx, sy, sx, sy]).float()])[0]
            shift = displacement_map(grid)
            panels += [draw_boxes(canvas, warped, (0, 255, 0)),
                       colorize(grid.pixel_magnification(0), vmax=4.0),
                       colorize(shift, vmax=max(float(shift.max()), 1.0))]
            titles += [f'{name} canvas + warped GT',
                       'magnification (0..4x)',
                       'offset field |shift| (source px)']
        picture = side_by_side(panels, titles, height=384)
        path = osp.join(out_dir, f'val_{index:03d}.png')
        cv2.imwrite(path, picture)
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
    parser.add_argument('--num-train', type=int, default=96)
    parser.add_argument('--num-val', type=int, default=24)
    parser.add_argument('--frame-size', type=int, nargs=2,
                        default=(1536, 1152), metavar=('W', 'H'))
    parser.add_argument('--canvas', type=int, nargs=2, default=(512, 384),
                        metavar=('W', 'H'), help='the detector input')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1])
    parser.add_argument('--iters', type=int, default=800,
                        help="iterations of a row with factor 1")
    parser.add_argument('--methods', nargs='+', default=list(METHODS),
                        help=f'rows to run, of {list(METHODS)} and --method')
    parser.add_argument('--method', action='append', default=[],
                        metavar='NAME=CONFIG', help='an extra row')
    parser.add_argument('--pictures', type=int, default=3,
                        help='val frames to draw (0: none)')
    parser.add_argument('--log-interval', type=int, default=50)
    parser.add_argument('--cfg-options', nargs='+', action=DictAction,
                        default={}, help='key=value overrides of every '
                        "method's config, as in mmdet's tools/train.py")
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
        methods[name] = (config, 1.0)
        if name not in args.methods:
            args.methods.append(name)
    unknown = [m for m in args.methods if m not in methods]
    if unknown:
        raise SystemExit(f'unknown --methods {unknown}: choose from '
                         f'{list(methods)} or add one with --method '
                         'NAME=CONFIG')
    clock = Clock()
    clock(f'{title}: {args.methods} x seeds {args.seeds}, '
          f'{args.iters} iterations each, canvas {tuple(args.canvas)}')
    spec = SyntheticDroneSpec(num_train=args.num_train,
                              num_val=args.num_val,
                              width=args.frame_size[0],
                              height=args.frame_size[1])
    manifest = make_synthetic_drone(args.data, seed=args.data_seed,
                                    spec=spec)
    clock(f'data ready in {args.data}')
    os.makedirs(args.out, exist_ok=True)
    rows, runners = [], {}
    batch_size = None
    for seed in args.seeds:
        for method in args.methods:
            config, factor = methods[method]
            cfg = load_config(config, args.data,
                              tuple(args.canvas), tuple(args.frame_size),
                              max(1, round(args.iters * factor)), seed,
                              osp.join(args.out, f'{method}_seed{seed}'),
                              args.log_interval, args.cfg_options)
            batch_size = cfg.train_dataloader.batch_size
            row, runner = run_one(method, cfg, clock)
            row['config'] = osp.relpath(config, ROOT) \
                if config.startswith(ROOT) else config
            rows.append(row)
            if seed == args.seeds[0]:
                runners[method] = runner
    summary = summarize(rows, args.methods)
    settings = dict(
        methods={r['method']: {k: r[k] for k in ('config', 'iters',
                                                   'warmup_iters')}
                 for r in rows if r['seed'] == args.seeds[0]},
        seeds=args.seeds, iters=args.iters, batch_size=batch_size,
        cfg_options=args.cfg_options,
        canvas=list(args.canvas), frame_size=list(args.frame_size),
        data=dict(folder=args.data, seed=args.data_seed,
                  counts=manifest['counts'],
                  generator_version=manifest['generator_version']),
        zoomdet_mm=zoomdet_mm.__version__, torch=torch.__version__,
        machine=f'{platform.machine()}, {os.cpu_count()} CPUs, '
        f'{"CUDA" if torch.cuda.is_available() else "no GPU"}',
        command=' '.join([osp.basename(sys.argv[0]), *sys.argv[1:]]))
    results = dict(settings=settings, summary=summary, runs=rows,
                   goals=goal_check(summary))
    if args.pictures > 0:
        clock(f'drawing {args.pictures} val frames')
        results['pictures'] = draw_pictures(
            runners, osp.join(args.out, 'pictures'), args.pictures)
    with open(osp.join(args.out, 'results.json'), 'w') as f:
        json.dump(results, f, indent=2)
    with open(osp.join(args.out, 'results.md'), 'w') as f:
        f.write(markdown(summary, rows, settings))
    print('\n' + console_table(summary))
    for line in results['goals']:
        print(line)
    clock(f'done: {osp.join(args.out, "results.md")}, results.json'
          + (', pictures/' if args.pictures > 0 else ''))
    return results


if __name__ == '__main__':
    main()
