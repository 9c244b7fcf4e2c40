"""ZoomDet's cost over uniform with the offset input computed in the main
process (``zoomdet``) and in the data workers (``zoomdet-worker-input``),
before and after in one run, by the synthetic benchmark's timers.

Train step: each config's ``train_step`` on batches of its own train
dataloader (its 2 workers), the three configs in alternating order
(``round_robin_samples``), as ``tools/synthetic_benchmark.py`` times
``uniform-matched``. Inference: ``measure_cost``, the benchmark's ms/image
(decode, pipeline, model, unwarp, one image at a time in this process: no
data workers, so the worker input moves no work there), the rows taking
turns image by image. Ratios are to ``uniform``, with the paired
quartiles of the rounds.

Example (the benchmark's data and seed-0 checkpoints; without them the
detectors are randomly initialised, which changes NMS's share of
inference)::

    python tools/analysis/offset_input_cost.py --data data/synthetic_drone \\
        --checkpoints outputs/benchmark --steps 40 --images 48 \\
        --json outputs/offset_input_cost.json
"""
import argparse
import json
import os.path as osp
import statistics
import tempfile
from typing import Dict, Optional, Sequence

from zoomdet_mm.apis import (allocator_settings, paired_ratio_quartiles,
                             round_robin_samples)
from zoomdet_mm.benchmark import load_config, measure_cost, train_step
from zoomdet_mm.benchmark.rows import CONFIGS, synthetic_config

#: row -> (config, the benchmark row whose checkpoint it tests)
ROWS = {
    'uniform': (synthetic_config('uniform_512x384'), 'uniform'),
    'zoomdet': (synthetic_config('zoomdet_512x384'), 'zoomdet'),
    'zoomdet-worker-input': (osp.join(
        CONFIGS, 'fcos_r18-slim_zoomdet-worker-input_512x384_'
        'synthetic-drone.py'), 'zoomdet'),
}


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', default='data/synthetic_drone')
    parser.add_argument('--checkpoints', default='outputs/benchmark',
                        help="a benchmark --out: its <row>_seed0/"
                        "iter_<iters>.pth are loaded for inference")
    parser.add_argument('--iters', type=int, default=600,
                        help='the checkpoints\' iterations')
    parser.add_argument('--steps', type=int, default=40,
                        help='timed train steps per config (0: skip)')
    parser.add_argument('--warmup', type=int, default=3)
    parser.add_argument('--images', type=int, default=48,
                        help='timed test images per config (0: skip)')
    parser.add_argument('--json', help='also write the results here')
    args = parser.parse_args(argv)

    work = tempfile.mkdtemp(prefix='offset_input_cost_')
    cfgs = {name: load_config(config, args.data, (512, 384), (1536, 1152),
                              args.iters, 0, osp.join(work, name))
            for name, (config, _) in ROWS.items()}
    out: Dict[str, object] = dict(allocator=allocator_settings())
    if args.steps:
        samples = round_robin_samples(
            {n: train_step(c) for n, c in cfgs.items()}, args.steps,
            warmup=args.warmup)
        out['train_step_s'] = {n: statistics.median(v)
                               for n, v in samples.items()}
        out['train_ratio'] = {
            n: dict(ratio=out['train_step_s'][n] / out['train_step_s'][
                'uniform'], quartiles=paired_ratio_quartiles(
                    samples[n], samples['uniform']))
            for n in cfgs if n != 'uniform'}
        for n, r in out['train_ratio'].items():
            print(f'train step {n} / uniform: {r["ratio"]:.3f} (paired '
                  'quartiles ' + ' / '.join(f'{q:.3f}' for q in
                                           r['quartiles']) + ')')
    if args.images:
        checkpoints = {}
        for name, (_, row) in ROWS.items():
            path = osp.join(args.checkpoints, f'{row}_seed0',
                            f'iter_{args.iters}.pth')
            checkpoints[name] = path if osp.isfile(path) else None
            if checkpoints[name] is None:
                print(f'{name}: no {path}, randomly initialised')
        cost = measure_cost(cfgs, checkpoints, args.images)
        out['inference'] = cost
        for n in cfgs:
            if n == 'uniform':
                continue
            ratio = cost[n]['ms_per_image'] / cost['uniform'][
                'ms_per_image']
            quartiles = cost[n]['ratio_to_uniform_quartiles']
            print(f'inference {n} / uniform: {ratio:.3f} ('
                  f'{cost[n]["ms_per_image"]:.1f} / '
                  f'{cost["uniform"]["ms_per_image"]:.1f} ms, paired '
                  'quartiles ' + ' / '.join(f'{q:.3f}' for q in quartiles)
                  + ')')
    print('goals: train step <= 1.15, inference <= 1.20 (issue 29)')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == '__main__':
    main()
