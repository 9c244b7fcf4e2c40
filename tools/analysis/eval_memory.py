"""Memory an evaluation holds per predicted image, with and without the grid.

mmdet's ``tools/test.py --out`` keeps every predicted data sample (moved to
the CPU) until the end. This tool runs a config's detector on ``--images``
images through ``test_step`` with the box-warp hook, keeps every output
sample the way ``DumpDetResults`` does, and records, every ``--every``
images, the bytes of tensor storage those samples hold and the process's
resident memory: once as the hook leaves samples by default (the grid
released after the unwarp; ``zoom_gt_ratios`` kept) and once with
``attach(model, keep_grid=True)`` (the grid kept, as before). Random
weights and images: memory does not depend on them.

Example::

    python tools/analysis/eval_memory.py \\
        configs/synthetic/fcos_r18-slim_zoomdet_512x384_synthetic-drone.py \\
        --images 300 --out outputs/eval_memory
"""
import argparse
import json
import os
import os.path as osp
from typing import Dict, Iterable, List

import cv2
import numpy as np
import torch
from mmengine.config import Config
from mmengine.registry import init_default_scope
from mmengine.structures import BaseDataElement, InstanceData

import zoomdet_mm
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample

MB = 2.0**20


def held_bytes(samples: Iterable) -> int:
    """Bytes of the distinct tensor storages reachable from ``samples``
    (a view of a batch tensor holds the whole batch)."""
    seen: Dict[int, int] = {}

    def visit(value) -> None:
        if isinstance(value, torch.Tensor):
            storage = value.untyped_storage()
            seen[storage.data_ptr()] = storage.nbytes()
        elif isinstance(value, BaseDataElement):
            for v in value.values():
                visit(v)
            for v in value.metainfo.values():
                visit(v)
        elif isinstance(value, dict):
            for v in value.values():
                visit(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                visit(v)
        elif hasattr(value, 'grid') and isinstance(value.grid, torch.Tensor):
            visit(value.grid)  # a ZoomGrid

    for s in samples:
        visit(s)
    return sum(seen.values())


def resident_bytes() -> int:
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * os.sysconf('SC_PAGE_SIZE')


def fake_batch(shape, batch_size: int, seed: int, boxes: int) -> dict:
    gen = torch.Generator().manual_seed(seed)
    h, w = shape
    inputs, samples = [], []
    for _ in range(batch_size):
        inputs.append(torch.randint(0, 256, (3, h, w), dtype=torch.uint8,
                                    generator=gen))
        xy = torch.rand(boxes, 2, generator=gen) * torch.tensor([w - 8, h - 8])
        gt = torch.cat([xy, xy + 4 + 4 * torch.rand(boxes, 2,
                                                    generator=gen)], 1)
        s = DetDataSample(metainfo=dict(img_shape=(h, w), ori_shape=(h, w),
                                        scale_factor=(1.0, 1.0)))
        s.gt_instances = InstanceData(bboxes=gt,
                                      labels=torch.zeros(boxes).long())
        samples.append(s)
    return dict(inputs=inputs, data_samples=samples)


def run(cfg: Config, images: int, every: int, keep_grid: bool,
        shape, batch_size: int, boxes: int) -> List[dict]:
    init_default_scope(cfg.get('default_scope', 'mmdet'))
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    model.eval()
    zoomdet_mm.attach(model, keep_grid=keep_grid)
    kept, rows = [], []
    base = resident_bytes()
    done = 0
    with torch.no_grad():
        while done < images:
            outputs = model.test_step(fake_batch(shape, batch_size, done,
                                                 boxes))
            kept.extend(o.cpu() for o in outputs)
            done += len(outputs)
            if done % every == 0 or done >= images:
                rows.append(dict(images=done,
                                 held_mb=held_bytes(kept) / MB,
                                 rss_growth_mb=(resident_bytes() - base)
                                 / MB))
                print(f'  keep_grid={keep_grid}: {done}/{images} images, '
                      f'held {rows[-1]["held_mb"]:.1f} MB, RSS +'
                      f'{rows[-1]["rss_growth_mb"]:.1f} MB', flush=True)
    return rows


def plot(results: Dict[str, List[dict]], path: str) -> None:
    """Held MB against images, one line per mode (a PNG)."""
    h, w, m = 360, 560, 50
    img = np.full((h, w, 3), 255, np.uint8)
    top = max(r['held_mb'] for rows in results.values() for r in rows) or 1
    last = max(r['images'] for rows in results.values() for r in rows)
    cv2.rectangle(img, (m, 20), (w - 20, h - m), (0, 0, 0), 1)
    colours = [(0, 128, 255), (0, 160, 0)]
    for k, (name, rows) in enumerate(results.items()):
        pts = np.array([[m + (w - 20 - m) * r['images'] / last,
                         h - m - (h - m - 20) * r['held_mb'] / top]
                        for r in rows], np.int32)
        cv2.polylines(img, [pts], False, colours[k], 2)
        cv2.putText(img, f'{name}: {rows[-1]["held_mb"]:.1f} MB', (m + 10,
                    40 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colours[k],
                    1)
    cv2.putText(img, f'images (0-{last})', (w // 2 - 40, h - 15),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    cv2.putText(img, f'held MB (0-{top:.0f})', (5, 14),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    cv2.imwrite(path, img)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('config')
    parser.add_argument('--images', type=int, default=300)
    parser.add_argument('--every', type=int, default=50)
    parser.add_argument('--batch-size', type=int, default=2)
    parser.add_argument('--boxes', type=int, default=100,
                        help='GT boxes per image (test pipelines load GT)')
    parser.add_argument('--shape', type=int, nargs=2, default=None,
                        metavar=('H', 'W'),
                        help="image size (default: the config's canvas)")
    parser.add_argument('--out', default='outputs/eval_memory')
    args = parser.parse_args()
    cfg = Config.fromfile(args.config)
    # canvas_scale: the (w, h) of the config's Resize, where it names one
    shape = tuple(args.shape) if args.shape else tuple(
        cfg.get('canvas_scale', (512, 384)))[::-1]
    os.makedirs(args.out, exist_ok=True)
    results = {}
    for keep_grid in (False, True):
        name = 'grid kept' if keep_grid else 'grid released (default)'
        results[name] = run(cfg, args.images, args.every, keep_grid, shape,
                            args.batch_size, args.boxes)
    with open(osp.join(args.out, 'eval_memory.json'), 'w') as f:
        json.dump(dict(config=args.config, shape=shape, results=results), f,
                  indent=1)
    plot(results, osp.join(args.out, 'eval_memory.png'))
    print(f'{"images":>7} ' + ' '.join(f'{n:>26}' for n in results))
    for rows in zip(*results.values()):
        print(f'{rows[0]["images"]:>7} ' + ' '.join(
            f'{r["held_mb"]:>11.1f} MB held, RSS +{r["rss_growth_mb"]:>5.0f}'
            for r in rows))
    print(f'wrote {args.out}/eval_memory.json and eval_memory.png')


if __name__ == '__main__':
    main()
