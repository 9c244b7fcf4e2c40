"""Cost of ZoomDet over the uniform detector, side by side in one run.

Builds the uniform detector of a config and its zoom twin with the same
weights where they share them, feeds both the same image, and prints
parameters, FLOPs and latency (paper Table 7) and a training-step time.
Several configs of the same detector (e.g. ZoomDet and ZoomDet-rb) are
measured against the one uniform detector in the same run, interleaved.
FLOPs come from mmengine's counter: the detector's forward on the canvas,
plus, for ZoomDet, the offset network on its input (the zoom runs in the
data preprocessor, which the counter does not see by itself) and the two
bilinear warps (4 multiply-adds per output value, grid_sample being
invisible to the counter); for ZoomDet-rb the offset convolution is in the
backbone and the resampling of its levels is added. Timing interleaves
the models and reports medians, alternating the order, so slow drifts of
the machine hit all of them. The overhead is also timed on its own, many
times (less noisy than two end-to-end latencies): the preprocessing, and
for a wrapped backbone (ZoomDet-rb, LZU) the wrapper on the same batch
with its inner backbone's features cached.

Example (Faster R-CNN R50-FPN at 800 x 1333, ZoomDet and ZoomDet-rb)::

    python tools/analysis/zoom_cost.py \\
        configs/uav/seadronessee/faster-rcnn_r50_fpn_zoomdet_4xb2-24e_seadronessee.py \\
        configs/uav/seadronessee/faster-rcnn_r50_fpn_zoomdet-rb_4xb2-24e_seadronessee.py \\
        --names zoomdet zoomdet-rb --shape 800 1333 --repeat 3 --train-repeat 2
"""
import argparse
import copy
import json
import os
import os.path as osp
from typing import Dict

import torch
from mmengine.config import Config

from zoomdet_mm.apis import allocator_settings, count_flops, time_round_robin
from zoomdet_mm.apis.uniform_twin import (build_models, make_batch,
                                          overhead_fns, overhead_seconds,
                                          train_step_fn)


def plot(rows: Dict[str, Dict[str, float]], path: str) -> None:
    """Side-by-side bars of each cost, uniform vs each zoom, as a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    keys = [('params', 1e6, 'parameters (M)'), ('flops', 1e9, 'GFLOPs'),
            ('latency_s', 1, 'latency (s)'),
            ('train_step_s', 1, 'train step (s)')]
    keys = [k for k in keys if k[0] in rows['uniform']]
    names = list(rows)
    colours = ['#888888', '#d9480f', '#1c7ed6', '#2f9e44', '#ae3ec9']
    fig, axes = plt.subplots(1, len(keys), figsize=(
        (2 + len(names)) * len(keys) / 1.3, 3))
    for ax, (key, unit, title) in zip(axes, keys):
        values = [rows[name][key] / unit for name in names]
        ax.bar(names, values, color=colours[:len(names)])
        ratios = ', '.join(f'{v / values[0]:.3f}' for v in values[1:])
        ax.set_title(f'{title}\nx uniform: {ratios}', fontsize=9)
        ax.tick_params(axis='x', labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('configs', nargs='+', metavar='config',
                        help='zoom configs of one detector')
    parser.add_argument('--names', nargs='+',
                        help='their row names (default: zoomdet for one '
                        "config, else each config's file name)")
    parser.add_argument('--shape', type=int, nargs=2, default=(800, 1333),
                        metavar=('H', 'W'), help='canvas (= source) shape')
    parser.add_argument('--repeat', type=int, default=3,
                        help='timed inference runs per model')
    parser.add_argument('--train-repeat', type=int, default=2,
                        help='timed training steps per model (0: skip)')
    parser.add_argument('--no-detection-grad', action='store_true',
                        help='zooms with detection_grad=False (the zoom '
                        'loss alone trains the offsets)')
    parser.add_argument('--json', help='also write the results here')
    parser.add_argument('--out', default='outputs/zoom_cost.png',
                        help='the bar chart (PNG)')
    args = parser.parse_args(argv)
    names = args.names or (['zoomdet'] if len(args.configs) == 1 else [
        osp.splitext(osp.basename(c))[0] for c in args.configs])
    if len(names) != len(args.configs) or 'uniform' in names or len(
            set(names)) != len(names):
        parser.error('--names: one distinct name per config, not '
                     "'uniform'")

    cfgs = [Config.fromfile(c) for c in args.configs]
    if args.no_detection_grad:
        for cfg in cfgs:
            cfg.model.data_preprocessor.detection_grad = False
    uniform, zooms = build_models(cfgs)
    models = dict(uniform=uniform, **dict(zip(names, zooms)))
    batch = make_batch(tuple(args.shape))
    rows = {name: count_flops(m, batch) for name, m in models.items()}
    with torch.no_grad():
        infer = time_round_robin(
            {name: (lambda m=m: m.test_step(copy.deepcopy(batch)))
             for name, m in models.items()}, args.repeat)
        # the detectors are the same but for the zoom: time it alone
        fns = {}
        for name, m in models.items():
            fns.update(overhead_fns(name, m, batch))
        parts = time_round_robin(fns, 5 * args.repeat)
        overhead = {name: overhead_seconds(parts, name) for name in models}
    for name in rows:
        rows[name]['latency_s'] = infer[name]
        rows[name]['overhead_s'] = overhead[name]
    if args.train_repeat:
        train = time_round_robin(
            {name: train_step_fn(m, batch) for name, m in models.items()},
            args.train_repeat)
        for name in rows:
            rows[name]['train_step_s'] = train[name]

    allocator = allocator_settings()
    print(f'configs: {args.configs}  canvas: {tuple(args.shape)}  '
          f'threads: {torch.get_num_threads()}  repeat: {args.repeat} / '
          f'{args.train_repeat} (medians, interleaved)  allocator: '
          f'{allocator or "glibc defaults"}')
    width = max(10, *(len(n) for n in rows))
    print(f'{"":{width}s} {"params (M)":>11s} {"GFLOPs":>9s} '
          f'{"latency s":>10s} {"overhead s":>10s} {"train s":>9s}')
    for name, r in rows.items():
        print(f'{name:{width}s} {r["params"] / 1e6:11.3f} '
              f'{r["flops"] / 1e9:9.2f} {r["latency_s"]:10.3f} '
              f'{r["overhead_s"]:10.3f} '
              f'{r.get("train_step_s", float("nan")):9.3f}')
    u = rows['uniform']
    ratios_by_row = {}
    for name in names:
        z = rows[name]
        ratios = dict(
            params_extra_M=(z['params'] - u['params']) / 1e6,
            flops_extra_pct=100 * (z['flops'] / u['flops'] - 1),
            latency_ratio=z['latency_s'] / u['latency_s'],
            # less noisy: the uniform latency plus the measured overhead
            # (preprocessing, and a wrapper's own work), over the uniform
            latency_ratio_from_overhead=1 + (z['overhead_s'] - u[
                'overhead_s']) / u['latency_s'])
        if args.train_repeat:
            ratios['train_step_ratio'] = z['train_step_s'] / u[
                'train_step_s']
        ratios_by_row[name] = ratios
        print(f'{name} overhead: ' + ', '.join(
            f'{k} = {v:.3f}' for k, v in ratios.items()))
    print('goals: ZoomDet params_extra_M <= 0.7, flops_extra_pct <= 3.7, '
          'latency_ratio <= 1.05, train_step_ratio <= 1.10; ZoomDet-rb '
          'params_extra_M <= 0.01, latency_ratio <= 1.02')
    os.makedirs(osp.dirname(osp.abspath(args.out)), exist_ok=True)
    plot(rows, args.out)
    print(f'chart: {args.out}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(dict(rows=rows, ratios=ratios_by_row[names[0]],
                           ratios_by_row=ratios_by_row,
                           configs=args.configs, names=names,
                           allocator=allocator,
                           shape=list(args.shape)), f, indent=2)


if __name__ == '__main__':
    main()
