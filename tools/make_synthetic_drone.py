"""Generate the synthetic drone dataset (seeded, cached) and a preview PNG.

Writes ``OUT/{train,val}/*.jpg``, ``OUT/annotations/{train,val}.json``
(COCO; classes swimmer, boat, buoy) and ``OUT/manifest.json``; a second run
with the same arguments finds it cached. ``OUT/preview.png`` shows the first
val frame with its boxes and a crop of its densest cluster. The configs in
``configs/synthetic/`` read it from ``data/synthetic_drone/`` or from
``SYNTHETIC_DRONE_ROOT``.

Example::

    python tools/make_synthetic_drone.py --out data/synthetic_drone --seed 0
"""
import argparse
import json
import os.path as osp
from typing import Optional, Sequence

import cv2
import numpy as np

from zoomdet_mm.datasets import SyntheticDroneSpec, make_synthetic_drone
from zoomdet_mm.visualization import (crop, densest_window, draw_boxes,
                                     side_by_side)


def preview(out_dir: str) -> str:
    """The first val frame with its boxes, whole and its densest cluster
    enlarged 3x."""
    with open(osp.join(out_dir, 'annotations', 'val.json')) as f:
        coco = json.load(f)
    first = coco['images'][0]
    image = cv2.imread(osp.join(out_dir, 'val', first['file_name']))
    boxes = np.array([[x, y, x + w, y + h] for x, y, w, h in
                      (a['bbox'] for a in coco['annotations']
                       if a['image_id'] == first['id'])]).reshape(-1, 4)
    window = densest_window(boxes, image.shape[:2], (256, 192))
    enlarged, shifted = crop(image, boxes, window, scale=3)
    picture = side_by_side(
        [draw_boxes(image, boxes, (0, 255, 0), thickness=2),
         draw_boxes(enlarged, shifted, (0, 255, 0))],
        [f'val frame 0: {len(boxes)} objects', 'densest cluster, x3'],
        height=480)
    path = osp.join(out_dir, 'preview.png')
    cv2.imwrite(path, picture)
    return path


def main(argv: Optional[Sequence[str]] = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default='data/synthetic_drone')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--num-train', type=int, default=96)
    parser.add_argument('--num-val', type=int, default=24)
    parser.add_argument('--size', type=int, nargs=2, default=(1536, 1152),
                        metavar=('W', 'H'), help='frame size')
    parser.add_argument('--workers', type=int, default=None,
                        help='processes (default: CPUs, at most 4)')
    args = parser.parse_args(argv)
    spec = SyntheticDroneSpec(num_train=args.num_train, num_val=args.num_val,
                              width=args.size[0], height=args.size[1])
    manifest = make_synthetic_drone(args.out, seed=args.seed, spec=spec,
                                    workers=args.workers)
    print(f'preview: {preview(args.out)}')
    return manifest


if __name__ == '__main__':
    main()
