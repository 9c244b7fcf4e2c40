"""Running a row, resuming it, and the benchmark's JSON files.

Each (row, seed) run writes ``result.json`` into its work dir with the key
of its settings (:func:`~zoomdet_mm.benchmark.keys.run_key`); a later
call with the same key reuses it instead of training again.
"""
import json
import os
import os.path as osp
import time
from typing import Callable, Optional

import numpy as np
from mmengine.config import Config
from mmengine.runner import Runner

from .configs import split_of
from .rows import COLUMNS, metric_value

#: Iterations left out of the seconds-per-iteration median (start-up).
TIMING_SKIP = 10
#: The file each run leaves in its work dir.
RESULT_FILE = 'result.json'
#: The files the benchmark leaves in its ``--out`` folder.
RESULTS_JSON, RESULTS_MD = 'results.json', 'results.md'


class Clock:
    """Prints what is happening with the time since the start."""

    def __init__(self) -> None:
        self.start = time.time()

    def __call__(self, message: str) -> None:
        minutes, seconds = divmod(int(time.time() - self.start), 60)
        print(f'[{minutes:02d}:{seconds:02d}] {message}', flush=True)


def seconds_per_iter(runner: Runner) -> float:
    """Median wall time of a training iteration (data + step), from the
    Runner's own ``IterTimerHook`` records."""
    times = runner.message_hub.get_scalar('train/time').data[0]
    times = times[TIMING_SKIP:] if len(times) > 2 * TIMING_SKIP else times
    return float(np.median(times))


def _reusable(path: str, key: str, name: str,
              log: Callable[[str], None]) -> Optional[dict]:
    """The run stored in ``path`` if it was made with ``key``."""
    if not osp.isfile(path):
        return None
    with open(path) as f:
        done = json.load(f)
    if done.get('key') == key:
        log(f'{name} seed {done["seed"]}: reusing {path}')
        return done
    return None


def _scores(row: dict) -> str:
    return ', '.join(f'{c} {metric_value(row, k, s):.2f}'
                     for c, k, s in COLUMNS)


def run_one(name: str, cfg: Config, key: str,
            log: Callable[[str], None] = print) -> dict:
    """Train and test one config, or reuse its finished run (same key).

    Returns:
        The run: ``method``, ``seed``, ``split``, ``iters``,
        ``warmup_iters``, ``s_per_iter``, ``train_s``, ``metrics``,
        ``checkpoint`` and ``key``, as stored in its ``result.json``.
    """
    path = osp.join(cfg.work_dir, RESULT_FILE)
    done = _reusable(path, key, name, log)
    if done is not None:
        return done
    if osp.isfile(path):
        log(f'{name}: {path} has other settings; training again')
    runner = Runner.from_cfg(cfg)
    log(f'training {name} (seed {cfg.randomness.seed}): '
        f'{cfg.train_cfg.max_iters} iterations, work dir {cfg.work_dir}')
    start = time.time()
    runner.train()
    train_s = time.time() - start
    split = split_of(cfg)
    log(f'testing {name} on the {split} split')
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
    log(f'{name} seed {row["seed"]}: ' + _scores(row)
        + f', {row["s_per_iter"]:.2f} s/iter')
    return row


def run_borrowed(name: str, cfg: Config, key: str, trained: dict,
                 log: Callable[[str], None] = print) -> dict:
    """Test one config with the checkpoint of another row's run
    (``trained``: its :func:`run_one` result), or reuse its finished test.

    Returns:
        ``trained`` with this row's ``method``, ``weights_of``,
        ``metrics`` and ``key``.
    """
    path = osp.join(cfg.work_dir, RESULT_FILE)
    done = _reusable(path, key, name, log)
    if done is not None:
        return done
    cfg.load_from = trained['checkpoint']
    log(f'testing {name} (seed {cfg.randomness.seed}) with the weights of '
        f'{trained["method"]}: {trained["checkpoint"]}')
    metrics = Runner.from_cfg(cfg).test()
    row = dict(trained, method=name, weights_of=trained['method'],
               metrics={k: float(v) for k, v in metrics.items()}, key=key)
    os.makedirs(cfg.work_dir, exist_ok=True)
    with open(path, 'w') as f:
        json.dump(row, f, indent=2)
    log(f'{name} seed {row["seed"]}: ' + _scores(row))
    return row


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


def write_results(results: dict, out_dir: str) -> str:
    """Write a benchmark's ``results.json`` into ``out_dir``; its path."""
    path = osp.join(out_dir, RESULTS_JSON)
    with open(path, 'w') as f:
        json.dump(results, f, indent=2)
    return path


def read_results(path: str) -> dict:
    """A benchmark's ``results.json`` (``settings``, ``summary``, ``runs``,
    ``goals``, optionally ``pictures``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a benchmark's results (with the fix).
    """
    if not osp.isfile(path):
        raise FileNotFoundError(
            f'{path} does not exist: give the results.json that '
            'tools/synthetic_benchmark.py (or tools/demo.py) wrote under '
            'its --out folder')
    with open(path) as f:
        results = json.load(f)
    missing = [k for k in ('settings', 'summary', 'runs')
               if not isinstance(results, dict) or k not in results]
    if missing:
        raise ValueError(
            f'{path} is not a benchmark results.json (no {missing}): give '
            'the results.json of tools/synthetic_benchmark.py, not a '
            "run's result.json or a timing file")
    return results
