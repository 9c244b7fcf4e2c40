"""Generate the synthetic drone dataset (seeded, cached) and a preview PNG.

Writes ``OUT/{train,val,test}/*.jpg``,
``OUT/annotations/{train,val,test}.json`` (COCO; classes swimmer, boat, buoy)
and ``OUT/manifest.json``, then prints the frames and objects per split; a
second run with the same arguments finds it cached. ``OUT/preview.png``
shows the first val frame with its boxes and a crop of its densest cluster.
The configs in ``configs/synthetic/`` read it from ``data/synthetic_drone/``
or from ``SYNTHETIC_DRONE_ROOT``.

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
    """Generate (or find cached) the dataset and its preview.

    Returns:
        the manifest, with per-split frame and object counts.
    """
    default = SyntheticDroneSpec()  # one source for the defaults
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default='data/synthetic_drone')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--num-train', type=int, default=default.num_train)
    parser.add_argument('--num-val', type=int, default=default.num_val)
    parser.add_argument('--num-test', type=int, default=default.num_test,
                        help='frames of the held-out test split')
    parser.add_argument('--size', type=int, nargs=2,
                        default=(default.width, default.height),
                        metavar=('W', 'H'), help='frame size')
    parser.add_argument('--workers', type=int, default=None,
                        help='processes (default: CPUs, at most 4)')
    args = parser.parse_args(argv)
    spec = SyntheticDroneSpec(num_train=args.num_train, num_val=args.num_val,
                              num_test=args.num_test, width=args.size[0],
                              height=args.size[1])
    manifest = make_synthetic_drone(args.out, seed=args.seed, spec=spec,
                                    workers=args.workers)
    for split, count in manifest['counts'].items():
        print(f"{split + ':':6s} {count['frames']} frames, "
              f"{count['objects']} objects")
    print(f'preview: {preview(args.out)}')
    return manifest


if __name__ == '__main__':
    main()
