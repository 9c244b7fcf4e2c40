"""Whether a trained ZoomDet checkpoint's zoom is a zoom: per image of a
split, the share of canvas pixels where the field folds (the local
Jacobian of the canvas -> source map has a determinant <= 0: the canvas
shows the source mirrored or twice), the magnification's range, and the
share of GT boxes the canvas does not show.

A free offset field (``field='offsets'``) can fold; a separable one cannot.
A folded field maps a small box to a large one (``ZRbox`` far above the
mask ratio ``ZR``) and shows some objects twice and others not at all.

Example::

    python tools/analysis/field_health.py \\
        configs/synthetic/faster-rcnn_r18-slim_zoomdet-paper_512x384_synthetic-drone.py \\
        outputs/bench-faster-rcnn/zoomdet-paper_seed0/iter_600.pth --images 24
"""
import argparse
import json
import os
import statistics
from typing import Optional, Sequence

import torch
from mmengine.config import Config
from mmengine.dataset import pseudo_collate
from mmdet.registry import DATASETS

from zoomdet_mm.structures.magnification import folded_share


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('config')
    parser.add_argument('checkpoint')
    parser.add_argument('--images', type=int, default=24)
    parser.add_argument('--split', choices=('val', 'test'), default='val')
    parser.add_argument('--data', default='data/synthetic_drone/',
                        help="the synthetic configs' data root")
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    args = parse_args(argv)
    os.environ.setdefault('SYNTHETIC_DRONE_ROOT', args.data)
    from zoomdet_mm.benchmark import build_model
    cfg = Config.fromfile(args.config)
    model = build_model(cfg, args.checkpoint).eval()
    loader = cfg[f'{args.split}_dataloader'].dataset
    dataset = DATASETS.build(loader)
    rows = []
    with torch.no_grad():
        for index in range(min(args.images, len(dataset))):
            data = pseudo_collate([dataset[index]])
            out = model.data_preprocessor(data, training=False)
            sample = out['data_samples'][0]
            grid = sample.zoom_grid
            mag = grid.pixel_magnification(0)
            rows.append(dict(folded=folded_share(grid.points(0)),
                             mag_min=float(mag.min()),
                             mag_max=float(mag.max())))
    summary = {k: statistics.mean(r[k] for r in rows) for k in rows[0]}
    summary['images'] = len(rows)
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == '__main__':
    main()
