"""Fit a zoom to an aerial frame's boxes and picture it (the zoom core alone).

Fits an offset field to magnify the frame's annotated objects by
minimising the zoom loss directly (what OffsetNet learns to predict), then
warps the frame, moves its boxes to the zoomed canvas and back, and writes a
picture: the source with its boxes, the uniform canvas, the zoomed canvas
with the warped boxes, and the magnification heat map.

Uses ``../shared/data/terrain2.png`` when present (its COCO boxes), and a
synthetic frame otherwise.

Example::

    python tools/analysis/fit_zoom.py --out outputs/fit_zoom
"""
import argparse
import json
import os
import os.path as osp
import time

import cv2
import numpy as np
import torch

from zoomdet_mm.structures import ZoomGrid, aligned_iou, zoom_loss
from zoomdet_mm.visualization import colorize, draw_boxes, side_by_side

HERE = osp.dirname(osp.abspath(__file__))
SHARED_FRAME = osp.join(HERE, '..', '..', '..', 'shared', 'data',
                        'terrain2.png')


def load_frame(path: str):
    """(BGR image, (N, 4) xyxy boxes) of a frame with a COCO json beside."""
    image = cv2.imread(path)
    with open(osp.splitext(path)[0] + '_coco.json') as f:
        coco = json.load(f)
    boxes = [[x, y, x + w, y + h] for x, y, w, h in
             (a['bbox'] for a in coco['annotations'])]
    return image, torch.tensor(boxes, dtype=torch.float32)


def synthetic_frame(seed: int = 0):
    rng = np.random.default_rng(seed)
    h, w = 480, 720
    noise = cv2.resize(rng.uniform(0, 1, (h // 16, w // 16, 3)), (w, h))
    image = (60 + 120 * noise).astype(np.uint8)
    boxes = []
    for _ in range(12):
        bw, bh = rng.integers(6, 20, 2)
        x, y = rng.integers(0, w - bw), rng.integers(0, h - bh)
        cv2.rectangle(image, (int(x), int(y)), (int(x + bw), int(y + bh)),
                      (240, 240, 240), -1)
        boxes.append([x, y, x + bw, y + bh])
    return image, torch.tensor(boxes, dtype=torch.float32)


def fit_offsets(src_shape, canvas_shape, boxes, steps: int,
                resolution=(24, 32), decay: float = 1.0) -> torch.Tensor:
    """Offsets that magnify ``boxes``: Adam on the zoom loss plus a
    smoothness-free L2 pull toward uniform (the weight decay of the
    paper)."""
    offsets = torch.zeros(1, 2, *resolution, requires_grad=True)
    optim = torch.optim.Adam([offsets], lr=3e-3)
    for step in range(steps):
        grid = ZoomGrid.from_offsets(offsets, src_shape, canvas_shape)
        m = grid.magnification([boxes])[0]
        loss = zoom_loss(m) + decay * offsets.pow(2).mean()
        optim.zero_grad()
        loss.backward()
        optim.step()
        if step % max(1, steps // 5) == 0 or step == steps - 1:
            print(f'  step {step + 1:3d}/{steps}: zoom loss '
                  f'{zoom_loss(m).item():.3f}, mean zoom ratio '
                  f'{m.mean().item():.2f}', flush=True)
    return offsets.detach()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--image', default=SHARED_FRAME,
                        help='an image with a *_coco.json beside it')
    parser.add_argument('--out', default='outputs/fit_zoom')
    parser.add_argument('--downsample', type=float, default=2.0,
                        help='canvas = source / downsample')
    parser.add_argument('--steps', type=int, default=60)
    args = parser.parse_args()

    start = time.time()
    if osp.exists(args.image):
        image, boxes = load_frame(args.image)
        print(f'frame: {args.image} ({len(boxes)} boxes)')
    else:
        image, boxes = synthetic_frame()
        print(f'frame: synthetic ({args.image} not found)')
    src = image.shape[:2]
    canvas = tuple(int(round(s / args.downsample)) for s in src)
    print(f'source {src} -> canvas {canvas}; fitting the offsets:')
    offsets = fit_offsets(src, canvas, boxes, args.steps)

    pixels = torch.from_numpy(image).permute(2, 0, 1)[None].float()
    uniform = ZoomGrid.uniform(src, canvas, batch_size=1)
    grid = ZoomGrid.from_offsets(offsets, src, canvas)
    ratios = {name: g.magnification([boxes])[0]
              for name, g in (('uniform', uniform), ('zoomed', grid))}
    rows = []
    for mode in ('nearest', 'exact'):
        zoomed = grid.to_zoomed([boxes], mode=mode)[0]
        back = grid.to_source([zoomed])[0]
        rows.append((mode, aligned_iou(back, boxes).mean().item()))

    def to_image(t: torch.Tensor) -> np.ndarray:
        return t[0].permute(1, 2, 0).clamp(0, 255).byte().numpy()

    zoomed_boxes = grid.to_zoomed([boxes])[0]
    picture = side_by_side(
        [draw_boxes(image, boxes),
         draw_boxes(to_image(uniform.warp(pixels)),
                    uniform.to_zoomed([boxes], 'exact')[0]),
         draw_boxes(to_image(grid.warp(pixels)), zoomed_boxes),
         colorize(grid.pixel_magnification(0), vmax=4.0)],
        ['source + GT', 'uniform canvas', 'zoomed canvas + warped GT',
         'magnification (0..4x)'])
    os.makedirs(args.out, exist_ok=True)
    path = osp.join(args.out, 'fit_zoom.png')
    cv2.imwrite(path, picture)

    print(f'{"":10s} {"mean zoom ratio":>16s} {"min":>6s}')
    for name, m in ratios.items():
        print(f'{name:10s} {m.mean().item():16.2f} {m.min().item():6.2f}')
    for mode, iou in rows:
        print(f'round-trip IoU ({mode}): {iou:.3f}')
    print(f'picture: {path}  ({time.time() - start:.1f} s)')


if __name__ == '__main__':
    main()
