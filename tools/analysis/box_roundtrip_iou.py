"""Round-trip IoU of GT boxes through a ZoomDet model's zoom (paper Fig. 5).

For each image of a dataset split (through the config's test pipeline),
the model's data preprocessor (its OffsetNet) gives the zoom; each GT box
goes to the zoomed canvas (``ZoomGrid.to_zoomed``: ``nearest``, the
paper's corner-aligned transform, and ``exact``) and back
(``ZoomGrid.to_source``), and is compared with itself in original-image
pixels. Prints, per COCO size bucket (box area in original-image pixels,
edges 32^2 and 96^2; crowd / ignored boxes left out; GT clipped to the
image first):

* the mean and minimum IoU (the paper reports > 92 % mean);
* the mean corner displacement tau (``corner_displacement``: the larger
  distance of the two corners from their originals, original pixels);
* the mean of the paper's sec. 3.5 lower bound, with each box's own tau,
  width w and height h: ``(wh - tau sqrt(w^2 + h^2)) / (wh + tau
  sqrt(w^2 + h^2))``, 0 where that is negative;
* how many boxes fall below their bound. The bound assumes both corners
  move in the same direction; corners that move independently (say, both
  inward) shrink a box more, so boxes can fall below it.

and writes a bar chart of the mean IoU by bucket and mode, with the mean
bounds marked, as a PNG.

The test pipeline must load the annotations after its resize, as mmdet's
do (GT boxes in original-image pixels).

Example::

    CFG=configs/uav/uavdt/retinanet_r50_fpn_zoomdet_4xb2-24e_uavdt.py
    python tools/analysis/box_roundtrip_iou.py --config $CFG \\
        --checkpoint work_dirs/$(basename $CFG .py)/epoch_24.pth \\
        --split val --max-images 200 --out outputs/roundtrip_iou.png
"""
import argparse
import copy
import os
import os.path as osp
import time
from typing import Dict, List, Optional, Sequence, Tuple

import torch
import torch.nn as nn
from mmdet.registry import DATASETS
from mmengine.dataset import BaseDataset, pseudo_collate
from torch import Tensor

from zoomdet_mm.apis.analysis import (BUCKET_NAMES, box_tensor,
                                      check_test_pipeline, load_zoomdet)
from zoomdet_mm.evaluation.zoom_ratio_metric import SIZE_BUCKETS
from zoomdet_mm.structures import (ZoomFrame, aligned_iou, box_area,
                                   clip_and_hold, corner_displacement)

MODES = ('nearest', 'exact')
FIGURE_INCHES = (6.4, 4.0)
FIGURE_DPI = 100


def iou_lower_bound(boxes: Tensor, tau: Tensor) -> Tensor:
    """Paper sec. 3.5: the smallest IoU of an ``(N, 4)`` xyxy box with its
    copy whose two corners both move by ``tau`` ``(N,)`` in one direction,
    ``(wh - tau d) / (wh + tau d)`` with ``d = sqrt(w^2 + h^2)``; 0 where
    that is negative. Same units for boxes and tau."""
    wh = boxes[:, 2:] - boxes[:, :2]
    area = wh.prod(dim=1)
    reach = tau * wh.norm(dim=1)
    return ((area - reach) / (area + reach).clamp(
        min=torch.finfo(area.dtype).tiny)).clamp(min=0)


def roundtrip(frame: ZoomFrame, gt: Tensor, mode: str) -> Dict[str, Tensor]:
    """``(N,)`` IoU, corner displacement tau and sec. 3.5 bound of GT boxes
    ``(N, 4)`` (xyxy, original pixels, float64) after the canvas and back,
    in original pixels; ``frame``: the image's frames, with its grid."""
    grid = frame.grid
    source = frame.from_original(gt).to(grid.grid.device)
    zoomed = grid.to_zoomed([source], mode=mode)
    back = frame.to_original(grid.to_source(zoomed)[0].cpu().double())
    tau = corner_displacement(back, gt)
    return dict(iou=aligned_iou(back, gt), tau=tau,
                bound=iou_lower_bound(gt, tau))


def measure(model: nn.Module, dataset: BaseDataset, num_images: int
            ) -> Tuple[Tensor, Dict[str, Dict[str, Tensor]]]:
    """``(N,)`` areas (original pixels^2) of the GT boxes of the first
    ``num_images`` images, and per mode their ``(N,)`` ``iou``, ``tau``
    and ``bound`` (see ``roundtrip``)."""
    areas: List[Tensor] = []
    parts: Dict[str, Dict[str, List[Tensor]]] = {
        m: dict(iou=[], tau=[], bound=[]) for m in MODES}
    start = time.time()
    for index in range(num_images):
        with torch.no_grad():
            data = model.data_preprocessor(pseudo_collate([dataset[index]]),
                                           False)
        sample = data['data_samples'][0]
        frame = ZoomFrame.of_meta(sample.zoom_source_meta, sample.zoom_grid)
        height, width = sample.zoom_source_meta['ori_shape'][:2]
        gt = clip_and_hold(box_tensor(sample.gt_instances.bboxes).cpu()
                           .double(), height, width, min_size=0.0)
        areas.append(box_area(gt))
        for mode in MODES:
            for key, value in roundtrip(frame, gt, mode).items():
                parts[mode][key].append(value)
        if (index + 1) % 50 == 0 or index + 1 == num_images:
            print(f'  {index + 1}/{num_images} images '
                  f'({time.time() - start:.0f} s)', flush=True)

    def joined(tensors: List[Tensor]) -> Tensor:
        return torch.cat(tensors) if tensors else torch.zeros(
            0, dtype=torch.float64)

    return joined(areas), {m: {k: joined(v) for k, v in p.items()}
                           for m, p in parts.items()}


def bucket_rows(area: Tensor, values: Dict[str, Tensor]) -> List[dict]:
    """Summary of one mode per COCO size bucket of ``area`` (half-open
    edges) and for all boxes: boxes, mean / min IoU, mean tau, mean bound,
    boxes below their bound."""
    buckets = [(BUCKET_NAMES[name], (area >= lo) & (area < hi))
               for name, lo, hi in SIZE_BUCKETS]
    buckets.append(('all', torch.ones_like(area, dtype=torch.bool)))
    rows = []
    for name, chosen in buckets:
        iou, bound = values['iou'][chosen], values['bound'][chosen]
        count = int(chosen.sum())
        rows.append(dict(
            bucket=name, boxes=count,
            mean_iou=iou.mean().item() if count else float('nan'),
            min_iou=iou.min().item() if count else float('nan'),
            mean_tau=values['tau'][chosen].mean().item()
            if count else float('nan'),
            mean_bound=bound.mean().item() if count else float('nan'),
            below_bound=int((iou < bound - 1e-9).sum())))
    return rows


def format_table(rows: Dict[str, List[dict]]) -> str:
    lines = [f'{"mode":8s} {"size":7s} {"boxes":>6s} {"mean IoU":>9s} '
             f'{"min IoU":>8s} {"mean tau px":>12s} {"mean bound":>11s} '
             f'{"below bound":>12s}']
    for mode, mode_rows in rows.items():
        for r in mode_rows:
            lines.append(
                f'{mode:8s} {r["bucket"]:7s} {r["boxes"]:6d} '
                f'{r["mean_iou"]:9.3f} {r["min_iou"]:8.3f} '
                f'{r["mean_tau"]:12.2f} {r["mean_bound"]:11.3f} '
                f'{r["below_bound"]:12d}')
    return '\n'.join(lines)


def bar_chart(rows: Dict[str, List[dict]], title: str, path: str) -> None:
    """Grouped bars of the mean IoU per bucket and mode, the mean bound of
    each as a black tick, box counts under the buckets; a
    ``FIGURE_INCHES * FIGURE_DPI`` pixel PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    buckets = [r['bucket'] for r in next(iter(rows.values()))]
    counts = [r['boxes'] for r in next(iter(rows.values()))]
    width = 0.8 / len(rows)
    fig, ax = plt.subplots(figsize=FIGURE_INCHES, dpi=FIGURE_DPI)
    for i, (mode, mode_rows) in enumerate(rows.items()):
        xs = [j + (i - (len(rows) - 1) / 2) * width
              for j in range(len(buckets))]
        means = [r['mean_iou'] if r['boxes'] else 0.0 for r in mode_rows]
        bars = ax.bar(xs, means, width, label=f'{mode} (mean IoU)')
        ax.bar_label(bars, labels=[f'{m:.3f}' if r['boxes'] else ''
                                   for m, r in zip(means, mode_rows)],
                     fontsize=7)
        ax.scatter(xs, [r['mean_bound'] if r['boxes'] else float('nan')
                        for r in mode_rows], marker='_', s=200,
                   color='black', label='sec. 3.5 bound (mean)'
                   if i == 0 else None)
    ax.set_xticks(range(len(buckets)))
    ax.set_xticklabels([f'{b}\n{n} boxes' for b, n in zip(buckets, counts)])
    ax.set_ylim(0, 1.25)
    ax.set_yticks([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_ylabel('IoU with the original box')
    ax.set_title(title, fontsize=9)
    ax.legend(loc='upper center', ncol=len(rows) + 1, fontsize=7)
    fig.tight_layout()
    os.makedirs(osp.dirname(osp.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    parser.add_argument('--config', required=True, help='a ZoomDet config')
    parser.add_argument('--checkpoint', required=True,
                        help='trained weights of the config')
    parser.add_argument('--split', default='val',
                        choices=('train', 'val', 'test'))
    parser.add_argument('--max-images', type=int,
                        help='the first N images of the split (all: unset)')
    parser.add_argument('--out', default='outputs/roundtrip_iou.png',
                        help='the bar chart PNG')
    parser.add_argument('--device', default='cpu')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> None:
    args = parse_args(argv)
    model = load_zoomdet(args.config, args.checkpoint, args.device)
    pipeline = model.cfg.val_dataloader.dataset.pipeline
    check_test_pipeline(pipeline)
    dataset_cfg = copy.deepcopy(model.cfg[f'{args.split}_dataloader'].dataset)
    dataset_cfg.pipeline = pipeline
    dataset = DATASETS.build(dataset_cfg)
    num_images = len(dataset) if args.max_images is None else min(
        args.max_images, len(dataset))
    print(f'{args.split}: {num_images} of {len(dataset)} images')
    area, values = measure(model, dataset, num_images)
    rows = {mode: bucket_rows(area, v) for mode, v in values.items()}
    print('GT box round trip (to_zoomed, then to_source) by COCO size, '
          'original-image pixels:')
    print(format_table(rows))
    bar_chart(rows, f'round-trip IoU of GT boxes: {osp.basename(args.config)}'
              f'\n{args.split}, {num_images} images', args.out)
    print(f'chart: {args.out}')


if __name__ == '__main__':
    main()
