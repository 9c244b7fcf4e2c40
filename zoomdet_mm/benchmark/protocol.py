"""The benchmark's protocol, end to end: data, compute matching, the runs,
the cost, the summary, the files.

Every row (a config) is trained from scratch with the same seed, canvas,
batch and data order, and scored once, at the end, on the scored split.
Before training, every row that trains a config of its own has its train
step timed against ZoomDet's (alternating): the ratio sets the matched
rows' iterations and every row's train compute. After training, every
row's cost is measured on its first seed's checkpoint. Every step is
cached under ``out`` by the key of what it depends on
(:mod:`zoomdet_mm.benchmark.keys`), so a later call with more seeds or
rows trains only what is new.
"""
import argparse
import os
import os.path as osp
import platform
import sys
from typing import Callable, Dict, List, Optional, Tuple

import torch
from mmengine.config import Config
from mmdet.registry import DATASETS

from ..apis import allocator_settings
from ..datasets import SyntheticDroneSpec, make_synthetic_drone
from ..version import __version__
from .compute import (build_model, measure_cost, measure_train_ratio,
                      row_iters, train_compute)
from .configs import load_config, set_kde_prior, split_dataset
from .keys import (borrowed_weights_key, compute_match_file, cost_key,
                   run_key, train_ratio_key)
from .options import BenchmarkOptions, options_from_args
from .pictures import draw_pictures
from .rows import MATCHED_TO, ROOT, Row, resolve_rows, timed_base
from .runs import (RESULTS_MD, Clock, cached, run_borrowed, run_one,
                   write_results)
from .tables import console_table, goal_check, markdown, summarize


def _relative_config(config: str) -> str:
    """A row's config as recorded: relative to the repository when in it."""
    return osp.relpath(config, ROOT) if config.startswith(ROOT) else config


def row_config(options: BenchmarkOptions, row: Row, method: str, seed: int,
               iters: int, log: Callable[[str], None] = print) -> Config:
    """Row ``method``'s config for one run: the options' data, canvas
    (times the row's factor), frames as the source, split and
    ``cfg_options``, ``iters`` iterations with ``seed``, its work dir
    ``<out>/<method>_seed<seed>``, and FOVEA's prior where it needs one
    (written under ``out`` if missing)."""
    canvas = tuple(int(round(c * row.canvas)) for c in options.canvas)
    cfg = load_config(row.config, options.data, canvas,
                      tuple(options.frame_size), iters, seed,
                      osp.join(options.out, f'{method}_seed{seed}'),
                      options.log_interval, options.split,
                      options.cfg_options)
    set_kde_prior(cfg, options.out, log)
    return cfg


def run_benchmark(options: BenchmarkOptions,
                  title: str = 'synthetic drone benchmark',
                  command: str = '',
                  log: Optional[Callable[[str], None]] = None) -> dict:
    """Run (or resume) the benchmark and write its files under
    ``options.out``: ``results.json``, ``results.md``, the runs' work dirs,
    the timings and, with ``options.pictures``, ``pictures/*.png``.

    Args:
        options: what to run.
        title: the first line printed.
        command: the command line, recorded in the settings.
        log: where progress goes (default: printed with the time since
            the start).

    Returns:
        ``results.json``'s content: ``settings``, ``summary``, ``runs``,
        ``goals`` and, with pictures, ``pictures``.

    Raises:
        ValueError: an unknown row, or an extra row that is not
            ``NAME=CONFIG`` with an existing file.
    """
    methods: Dict[str, Row] = resolve_rows(options.methods, options.method,
                                             options.detector)
    # an extra row runs without being listed again in --methods
    names: List[str] = list(options.methods)
    for extra in options.method:
        if extra.partition('=')[0] not in names:
            names.append(extra.partition('=')[0])
    seeds = list(options.seeds)
    log = log or Clock()
    log(f'{title}: {options.detector} {names} x seeds {seeds}, '
        f'{options.iters} '
        f'iterations, canvas {tuple(options.canvas)}, scored on the '
        f'{options.split} split')
    spec = SyntheticDroneSpec(num_train=options.num_train,
                              num_val=options.num_val,
                              num_test=options.num_test,
                              width=options.frame_size[0],
                              height=options.frame_size[1])
    manifest = make_synthetic_drone(options.data, seed=options.data_seed,
                                    spec=spec)
    data = dict(folder=osp.abspath(options.data), seed=options.data_seed,
                counts=manifest['counts'],
                generator_version=manifest['generator_version'])
    log(f'data ready in {options.data}')
    os.makedirs(options.out, exist_ok=True)

    def config_of(method: str, seed: int, iters: int) -> Config:
        return row_config(options, methods[method], method, seed, iters,
                          log)

    # ZoomDet's train step over that of every row that trains a config of
    # its own: the matched rows' iterations and every row's train compute
    ratios: Dict[str, dict] = {}
    for base in dict.fromkeys(timed_base(methods, m) for m in names):
        if base == MATCHED_TO:
            continue
        pair = {n: config_of(n, seeds[0], options.iters)
                for n in (base, MATCHED_TO)}
        ratios[base] = cached(
            osp.join(options.out, compute_match_file(base)),
            train_ratio_key(pair[base], pair[MATCHED_TO], data,
                            options.timing_steps),
            lambda pair=pair: measure_train_ratio(pair, options.timing_steps,
                                                  3, log),
            refresh=options.retime)

    def iters_of(method: str) -> int:
        return row_iters(methods, method, options.iters, ratios)

    runs, batch_size = [], None
    final: Dict[str, Tuple[Config, str, str]] = {}
    for seed in seeds:
        for method in names:
            cfg = config_of(method, seed, iters_of(method))
            batch_size = cfg.train_dataloader.batch_size
            key = run_key(cfg, data)
            source = methods[method].weights_of
            if source is None:
                run = run_one(method, cfg, key, log)
            else:
                trained_cfg = config_of(source, seed, iters_of(source))
                trained_key = run_key(trained_cfg, data)
                trained = run_one(source, trained_cfg, trained_key, log)
                run = run_borrowed(method, cfg,
                                   borrowed_weights_key(key, trained_key),
                                   trained, log)
            run['config'] = _relative_config(methods[method].config)
            runs.append(run)
            if seed == seeds[0]:
                final[method] = (cfg, run['checkpoint'], key)
    cost = None
    if options.timing_images > 0:
        cost = cached(
            osp.join(options.out, 'cost.json'),
            cost_key([(m, k) for m, (_, _, k) in final.items()],
                     options.timing_images),
            lambda: measure_cost({m: c for m, (c, _, _) in final.items()},
                                 {m: p for m, (_, p, _) in final.items()},
                                 options.timing_images, log),
            refresh=options.retime)
    compute = {m: train_compute(methods, m, iters_of, ratios)
               for m in names}
    summary = summarize(runs, names, cost, compute)
    train_step_cost = ratios.get('uniform')
    settings = dict(
        split=options.split, detector=options.detector,
        methods={r['method']: {k: r[k] for k in ('config', 'iters',
                                                   'warmup_iters')}
                 for r in runs if r['seed'] == seeds[0]},
        seeds=seeds, iters=options.iters, batch_size=batch_size,
        train_step=train_step_cost, train_step_ratios=ratios,
        cfg_options=options.cfg_options,
        canvas=list(options.canvas), frame_size=list(options.frame_size),
        data=data, zoomdet_mm=__version__,
        torch=torch.__version__,
        machine=f'{platform.machine()}, {os.cpu_count()} CPUs, '
        f'{"CUDA" if torch.cuda.is_available() else "no GPU"}',
        allocator=allocator_settings(),
        command=command)
    goals = goal_check(summary, train_step_cost)
    results = dict(settings=settings, summary=summary, runs=runs,
                   goals=goals)
    if options.pictures > 0:
        shown = options.picture_split or options.split
        log(f'drawing {options.pictures} {shown} frames')
        models = {m: (build_model(c, p).eval(),
                      DATASETS.build(split_dataset(c, options.split, shown)))
                  for m, (c, p, _) in final.items()}
        results['pictures'] = draw_pictures(
            models, osp.join(options.out, 'pictures'), options.pictures,
            shown)
    write_results(results, options.out)
    with open(osp.join(options.out, RESULTS_MD), 'w') as f:
        f.write(markdown(summary, runs, settings))
    print(f'\nscored on the {options.split} split\n'
          + console_table(summary))
    for line in goals:
        print(line)
    log(f'done: {osp.join(options.out, RESULTS_MD)}, results.json'
        + (', pictures/' if options.pictures > 0 else ''))
    return results


def run_command_line(args: argparse.Namespace, title: str) -> dict:
    """:func:`run_benchmark` with the parsed options of a command line
    (:func:`~zoomdet_mm.benchmark.options.add_benchmark_arguments`),
    recording ``sys.argv``; a row that does not resolve exits with its
    message, as a usage error does."""
    try:
        resolve_rows(args.methods, args.method, args.detector)
    except ValueError as error:
        raise SystemExit(str(error)) from error
    command = ' '.join([osp.basename(sys.argv[0]), *sys.argv[1:]])
    return run_benchmark(options_from_args(args), title, command)
