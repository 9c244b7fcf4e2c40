"""Picture of a ZoomDet model's zoom of one image, and its GT zoom ratios.

Runs the config's data preprocessor (the OffsetNet and the zoom) on one
image and, with a checkpoint, the detector's prediction, then writes one
PNG of four panels:

1. the original image with its GT boxes (green) and the predictions
   (red, with a checkpoint);
2. the zoomed canvas (``ZoomGrid.warp`` of the source) with the GT boxes
   moved onto it (``ZoomGrid.to_zoomed``);
3. the magnification at each canvas pixel
   (``ZoomGrid.pixel_magnification``, relative to the uniform resize);
4. the offset field's magnitude: how far, in source pixels, each canvas
   pixel's source position is from its uniform-resize position.

and prints the mean zoom ratio (``ZoomGrid.magnification``, uniform = 1) of
the GT boxes by COCO size (box area in original-image pixels, edges 32^2
and 96^2; crowd / ignored boxes left out).

The image is a file (``--image``, its GT boxes from an optional COCO json
``--ann``) or a sample of the config's dataset (``--index``, ``--split``);
either goes through the config's test pipeline (``val_dataloader``), which
must load the annotations after its resize, as mmdet's do, so that GT boxes
stay in original-image pixels.

Without a checkpoint the OffsetNet is at its zero init, so the zoom is the
uniform resize; ``--random-offsets RMS`` redraws its last convolution
(Gaussian weights, the bias that cancels their mean shift), scaled so that
its offsets on this image have that root mean square, in ``grid_sample``
units (a fraction of half the image width / height): a demo of a
non-uniform zoom.

Example::

    CFG=configs/uav/uavdt/retinanet_r50_fpn_zoomdet_4xb2-24e_uavdt.py
    python tools/analysis/visualize_zoom.py --config $CFG \\
        --image ../shared/data/terrain2.png \\
        --ann ../shared/data/terrain2_coco.json \\
        --random-offsets 0.01 --out outputs/zoom/terrain2.png
"""
import argparse
import copy
import json
import os
import os.path as osp
from typing import List, Optional, Sequence

import cv2
import mmcv
import torch
import torch.nn as nn
from mmdet.registry import DATASETS
from mmengine.config import Config
from mmengine.dataset import Compose, pseudo_collate
from torch import Tensor

from zoomdet_mm.apis.analysis import (BUCKET_NAMES, box_tensor,
                                      check_test_pipeline, load_zoomdet)
from zoomdet_mm.evaluation.zoom_ratio_metric import SIZE_BUCKETS
from zoomdet_mm.structures import ZoomFrame, box_area
from zoomdet_mm.visualization import colorize, draw_boxes, side_by_side
from zoomdet_mm.visualization.panels import displacement_map, tensor_to_image

GT_COLOR = (0, 255, 0)
PRED_COLOR = (0, 0, 255)


def coco_instances(ann_file: str, image_path: str) -> List[dict]:
    """mmdet ``instances`` (xyxy ``bbox``, ``bbox_label``, ``ignore_flag``
    from ``iscrowd``) of the image of a COCO json whose ``file_name`` has
    the image's base name (or of its only image)."""
    with open(ann_file) as f:
        coco = json.load(f)
    name = osp.basename(image_path)
    images = [im for im in coco['images']
              if osp.basename(im['file_name']) == name]
    if not images and len(coco['images']) == 1:
        images = coco['images']
    if len(images) != 1:
        raise ValueError(f'{ann_file} has {len(images)} images named {name}')
    label_of = {c['id']: i for i, c in enumerate(coco['categories'])}
    return [dict(bbox=[x, y, x + w, y + h],
                 bbox_label=label_of[a['category_id']],
                 ignore_flag=int(a.get('iscrowd', 0)))
            for a in coco['annotations'] if a['image_id'] == images[0]['id']
            for x, y, w, h in [a['bbox']]]


def load_sample(cfg: Config, image: Optional[str], ann: Optional[str],
                index: int, split: str) -> dict:
    """A batch of one image (``inputs``, ``data_samples``) through the
    config's test pipeline: the file ``image`` (GT from ``ann``) or sample
    ``index`` of the ``split`` dataset."""
    pipeline = cfg.val_dataloader.dataset.pipeline
    check_test_pipeline(pipeline)
    if image is not None:
        instances = coco_instances(ann, image) if ann else []
        sample = Compose(pipeline)(dict(img_path=image, img_id=0,
                                        instances=instances))
    else:
        dataset_cfg = copy.deepcopy(cfg[f'{split}_dataloader'].dataset)
        dataset_cfg.pipeline = pipeline
        sample = DATASETS.build(dataset_cfg)[index]
    return pseudo_collate([sample])


def randomize_offset_conv(model: nn.Module, batch: dict, rms: float,
                          seed: int) -> None:
    """Redraw the OffsetNet's last convolution: Gaussian weights, and the
    bias and scale that give the offsets of ``batch`` zero mean per
    channel (no overall shift) and root mean square ``rms`` (offsets are
    affine in the weights and bias)."""
    preprocessor = model.data_preprocessor
    conv = preprocessor.zoom_generator.offset_net.offset_conv
    generator = torch.Generator().manual_seed(seed)
    offsets: List[Tensor] = []
    handle = preprocessor.zoom_generator.offset_net.register_forward_hook(
        lambda module, args, output: offsets.append(output))
    try:
        with torch.no_grad():
            conv.weight.copy_(torch.randn(conv.weight.shape,
                                          generator=generator))
            conv.bias.zero_()
            preprocessor(copy.deepcopy(batch), False)
    finally:
        handle.remove()
    with torch.no_grad():
        mean = offsets[0].mean(dim=(0, 2, 3))
        spread = (offsets[0] - mean[None, :, None, None]).pow(2).mean()
        scale = rms / spread.sqrt().clamp(min=1e-12)
        conv.weight.mul_(scale)
        conv.bias.copy_(-scale * mean)


def zoom_ratio_table(areas: Tensor, ratios: Tensor) -> str:
    """Mean zoom ratio per COCO size bucket (half-open edges)."""
    lines = [f'{"size":8s} {"boxes":>6s} {"mean zoom ratio":>16s}']
    rows = [(BUCKET_NAMES[name], (areas >= lo) & (areas < hi))
            for name, lo, hi in SIZE_BUCKETS]
    rows.append(('all', torch.ones_like(areas, dtype=torch.bool)))
    for name, chosen in rows:
        mean = (f'{ratios[chosen].mean().item():16.3f}' if chosen.any()
                else f'{"-":>16s}')
        lines.append(f'{name:8s} {int(chosen.sum()):6d} {mean}')
    return '\n'.join(lines)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    parser.add_argument('--config', required=True, help='a ZoomDet config')
    parser.add_argument('--checkpoint', help='trained weights (optional)')
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument('--image', help='an image file')
    source.add_argument('--index', type=int,
                        help="a sample of the config's --split dataset")
    parser.add_argument('--ann', help='COCO json with the --image GT boxes')
    parser.add_argument('--split', default='val',
                        choices=('train', 'val', 'test'))
    parser.add_argument('--out', default='outputs/zoom/zoom.png',
                        help='the PNG to write')
    parser.add_argument('--random-offsets', type=float, metavar='RMS',
                        help='redraw the OffsetNet last conv (demo)')
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of --random-offsets')
    parser.add_argument('--score-thr', type=float, default=0.3,
                        help='predictions drawn from this score up')
    parser.add_argument('--max-zoom', type=float, default=4.0,
                        help='magnification at the top of its colour map')
    parser.add_argument('--height', type=int, default=360,
                        help='panel height in pixels')
    parser.add_argument('--device', default='cpu')
    args = parser.parse_args(argv)
    if args.ann and not args.image:
        parser.error('--ann goes with --image')
    return args


def main(argv: Optional[Sequence[str]] = None) -> None:
    args = parse_args(argv)
    model = load_zoomdet(args.config, args.checkpoint, args.device)
    batch = load_sample(model.cfg, args.image, args.ann, args.index,
                        args.split)
    if args.random_offsets is not None:
        randomize_offset_conv(model, batch, args.random_offsets, args.seed)
    source_image = batch['inputs'][0]
    with torch.no_grad():
        data = model.data_preprocessor(copy.deepcopy(batch), False)
        sample = data['data_samples'][0]
        grid = sample.zoom_grid
        gt = box_tensor(sample.gt_instances.bboxes).float().cpu()
        gt_source = ZoomFrame.of_meta(sample.zoom_source_meta).from_original(
            gt).to(grid.grid.device)
        gt_zoomed = grid.to_zoomed([gt_source])[0]
        ratios = grid.magnification([gt_source])[0].cpu()
        canvas = grid.warp(source_image[None].to(grid.grid.device).float())
        predictions = None
        if args.checkpoint:
            pred = model(**data, mode='predict')[0].pred_instances
            predictions = box_tensor(pred.bboxes)[pred.scores >=
                                                  args.score_thr]

    original = mmcv.imread(sample.img_path)
    thickness = max(1, round(original.shape[0] / args.height))
    original = draw_boxes(original, gt, GT_COLOR, thickness)
    title = f'original + GT ({len(gt)})'
    if predictions is not None:
        original = draw_boxes(original, predictions, PRED_COLOR, thickness)
        title += f' + predictions >= {args.score_thr} ({len(predictions)})'
    zoomed = draw_boxes(tensor_to_image(canvas[0]), gt_zoomed, GT_COLOR,
                        max(1, round(canvas.shape[-2] / args.height)))
    displacement = displacement_map(grid)
    picture = side_by_side(
        [original, zoomed,
         colorize(grid.pixel_magnification(0), vmax=args.max_zoom),
         colorize(displacement)],
        [title, 'zoomed canvas + warped GT',
         f'magnification (0..{args.max_zoom:g}x)',
         f'offset (0..{displacement.max().item():.1f} source px)'],
        height=args.height)
    os.makedirs(osp.dirname(osp.abspath(args.out)), exist_ok=True)
    cv2.imwrite(args.out, picture)

    areas = box_area(gt)
    print(f'image: {sample.img_path}  source {grid.src_shapes[0]} -> '
          f'canvas {grid.out_shapes[0]}')
    if predictions is not None:
        print(f'predictions: {len(predictions)} with score >= '
              f'{args.score_thr:g}')
    print('GT zoom ratio by COCO size (original-image pixels; uniform = 1):')
    print(zoom_ratio_table(areas, ratios))
    print(f'picture: {args.out}')


if __name__ == '__main__':
    main()
