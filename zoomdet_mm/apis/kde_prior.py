"""FOVEA's dataset-wide KDE saliency prior (KDE-SD) from COCO boxes.

For each image of a COCO-format annotation file, the KDE saliency of its
boxes (:func:`zoomdet_mm.structures.box_kde`: ``1 + a sum_b g_b``, one
Gaussian per box at its centre, per-axis variance ``bandwidth x box side``,
in that image's source pixels, see ``resize``) is computed on the ``m x n``
lattice spanning the image, and the maps are averaged over the images (an
image without boxes adds the uniform floor).
``KDEGenerator(test_saliency='prior', prior=OUT_JSON)`` zooms every test
image by it. Used by ``tools/analysis/kde_prior.py`` and the benchmark's
FOVEA rows (:mod:`zoomdet_mm.benchmark`).
"""
import json
import os
import os.path as osp
from collections import Counter
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch
from mmcv.image import rescale_size
from mmengine.utils import ProgressBar
from torch import Tensor

from ..structures import ZoomFrame, box_kde
from ..visualization import heat_map_with_bar

PICTURE_SIZE = (720, 400)  # (w, h) of the heat map and its bar


def usable_boxes(coco: dict, path: str
                 ) -> Tuple[List[dict], Dict[int, List[List[float]]],
                            Counter]:
    """The images, each image id's xyxy boxes (pixels) and the skipped
    boxes counted by reason.

    Raises:
        ValueError: no images or no usable box (with the fix).
    """
    images = coco.get('images') or []
    if not images:
        raise ValueError(
            f'{path} has no images: give the COCO-format detection '
            'annotation file of the training split (with "images" and '
            '"annotations"), e.g. one written by '
            'tools/dataset_converters/visdrone2coco.py')
    sizes = {img['id']: (img['height'], img['width']) for img in images}
    boxes: Dict[int, List[List[float]]] = {i: [] for i in sizes}
    skipped: Counter = Counter()
    for ann in coco.get('annotations') or []:
        if ann.get('image_id') not in sizes:
            skipped['unknown image'] += 1
            continue
        if ann.get('iscrowd', 0):
            skipped['crowd'] += 1
            continue
        if ann.get('ignore', False):
            skipped['ignore'] += 1
            continue
        x, y, w, h = ann['bbox']
        height, width = sizes[ann['image_id']]
        if w < 1 or h < 1 or ann.get('area', 1) <= 0:
            skipped['smaller than 1 px'] += 1
            continue
        if (min(x + w, width) - max(x, 0)) <= 0 or (
                min(y + h, height) - max(y, 0)) <= 0:
            skipped['outside the image'] += 1
            continue
        boxes[ann['image_id']].append([x, y, x + w, y + h])
    if not any(boxes.values()):
        raise ValueError(
            f'{path} has {len(images)} images but no usable box (skipped: '
            f'{dict(skipped) or "none, no annotations"}): give the '
            'annotation file of the training split, with its boxes')
    return images, boxes, skipped


def source_scale(height: int, width: int,
                 resize: Optional[Sequence[int]]) -> Tuple[float, float]:
    """``(sx, sy)`` of mmdet's ``Resize(scale=resize, keep_ratio=True)``
    for an image (1, 1 without ``resize``)."""
    if resize is None:
        return 1.0, 1.0
    (new_w, new_h) = rescale_size((width, height), tuple(resize))
    return new_w / width, new_h / height


def kde_prior(images: Sequence[dict], boxes: Dict[int, List[List[float]]],
              lattice: Tuple[int, int], bandwidth: float, amplitude: float,
              resize: Optional[Sequence[int]] = None) -> Tensor:
    """``(m, n)`` mean over the images of their boxes' ``box_kde`` in
    source pixels (``resize``), double precision, one image at a time,
    with a progress bar."""
    bw = torch.tensor(float(bandwidth), dtype=torch.float64)
    amp = torch.tensor(float(amplitude), dtype=torch.float64)
    total = torch.zeros(lattice, dtype=torch.float64)
    progress = ProgressBar(len(images))
    for img in images:
        sx, sy = source_scale(img['height'], img['width'], resize)
        b = torch.tensor(boxes[img['id']], dtype=torch.float64).reshape(-1, 4)
        b = ZoomFrame((sx, sy)).from_original(b)
        shape = (round(img['height'] * sy), round(img['width'] * sx))
        total += box_kde([b], [shape], lattice, bw, amp)[0]
        progress.update()
    print()
    return total / len(images)


def write_picture(saliency: Tensor, path: str, title: str) -> None:
    """A heat map of the prior with its colour bar, as a PNG."""
    picture = heat_map_with_bar(saliency, vmin=float(saliency.min()),
                                label='saliency', size=PICTURE_SIZE)
    bar = np.full((28, picture.shape[1], 3), 255, np.uint8)
    picture = np.concatenate([bar, picture], axis=0)
    cv2.putText(picture, title, (4, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    os.makedirs(osp.dirname(osp.abspath(path)), exist_ok=True)
    if not cv2.imwrite(path, picture):
        raise OSError(f'could not write the picture {path!r} (its '
                      'extension must be an image format, e.g. .png)')


def write_kde_prior(ann_json: str, out_json: str, bandwidth: float = 64.0,
                    amplitude: float = 1.0,
                    lattice: Tuple[int, int] = (31, 51),
                    resize: Optional[Sequence[int]] = None,
                    picture: Optional[str] = None) -> dict:
    """Write the KDE prior of the boxes of ``ann_json`` to ``out_json``.

    Args:
        ann_json: COCO-format annotation file (the training split).
        out_json: the prior file to write: ``lattice [m, n]``,
            ``saliency`` (m rows of n), ``bandwidth``, ``amplitude``,
            ``resize``, ``images``, ``boxes``, ``skipped`` and ``source``.
        bandwidth: source pixels: variance = bandwidth x box side (the
            ``KDEGenerator``'s).
        amplitude: weight of the boxes against the floor 1.
        lattice: ``(rows, cols)``, the ``KDEGenerator``'s lattice.
        resize: the training pipeline's ``Resize`` scale ``(w, h)``
            (keep_ratio): boxes in its pixels; ``None``: original pixels.
        picture: also write a PNG heat map here.

    Returns:
        What was written to ``out_json``.
    """
    m, n = lattice
    if m < 2 or n < 2:
        raise ValueError(f'--lattice needs rows, cols >= 2, got {m} {n}')
    if not bandwidth > 0 or not amplitude >= 0:
        raise ValueError('--bandwidth must be > 0 and --amplitude >= 0, got '
                         f'{bandwidth} and {amplitude}')
    if not osp.isfile(ann_json):
        raise FileNotFoundError(
            f'{ann_json} does not exist: give the COCO-format '
            'annotation file of the training split (the ann_file of the '
            "config's train_dataloader, under its data_root)")
    with open(ann_json) as f:
        coco = json.load(f)
    images, boxes, skipped = usable_boxes(coco, ann_json)
    used = sum(len(b) for b in boxes.values())
    print(f'{ann_json}: {len(images)} images, {used} boxes used, '
          f'{sum(skipped.values())} skipped'
          + (f' ({", ".join(f"{k}: {v}" for k, v in skipped.items())})'
             if skipped else ''))
    if resize is not None and min(resize) < 1:
        raise ValueError(f'--resize needs W, H >= 1, got {resize}')
    saliency = kde_prior(images, boxes, (m, n), bandwidth, amplitude, resize)
    out = dict(lattice=[m, n], saliency=saliency.tolist(),
               bandwidth=bandwidth, amplitude=amplitude,
               resize=resize, images=len(images), boxes=used,
               skipped=dict(skipped),
               source=osp.abspath(ann_json))
    os.makedirs(osp.dirname(osp.abspath(out_json)), exist_ok=True)
    with open(out_json, 'w') as f:
        json.dump(out, f)
    print(f'prior: {out_json} ({m} x {n}, saliency '
          f'{float(saliency.min()):.4g} .. {float(saliency.max()):.4g})')
    if picture:
        write_picture(saliency, picture,
                      f'KDE-SD prior: {osp.basename(ann_json)}, '
                      f'{len(images)} images, {used} boxes')
        print(f'picture: {picture}')
    return out
