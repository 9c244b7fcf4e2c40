"""The benchmark's pictures: what the zoom changed on a few frames.

Per frame, one grid: the GT on the crop where the rows differ most, then per
row which GT boxes it found (green) and which it missed (red) on that crop
(:func:`zoomdet_mm.visualization.found_missed_panels`), then per zooming row
its canvas with the warped GT and its magnification map.
"""
import os
import os.path as osp
from typing import Dict, List, Tuple

import cv2
import numpy as np
import torch
from mmengine.dataset import pseudo_collate

from ..structures import ZoomFrame, ZoomGrid
from ..visualization import (draw_boxes, found_missed_panels,
                             heat_map_with_bar, panel_grid)
from ..visualization.panels import tensor_to_image

#: (w, h) of a panel: readable at screen size, 3 to a row.
PICTURE_CELL = (480, 360)
#: The crop's enlargement, and its (w, h) in frame pixels: enlarged, it
#: fills a panel exactly, so its one-colour box lines are not resampled.
CROP_SCALE = 2
CROP_SIZE = (PICTURE_CELL[0] // CROP_SCALE, PICTURE_CELL[1] // CROP_SCALE)


def _boxes(instances) -> np.ndarray:
    boxes = instances.bboxes
    return (boxes.tensor if hasattr(boxes, 'tensor') else boxes).cpu().numpy()


def zoom_panels(sample, pixels: torch.Tensor, gt: np.ndarray
                ) -> Tuple[List[np.ndarray], str]:
    """A zooming row's canvas with the warped GT and its magnification map
    (0-3x uniform), for one predicted sample.

    Args:
        sample: the row's prediction, with its ``zoom_grid`` (and for LZU
            ``zoom_feature_grid``) and ``zoom_source_meta``.
        pixels: ``(C, H, W)`` the source image the row was given.
        gt: ``(N, 4)`` xyxy GT boxes in original pixels.

    Returns:
        The two panels.
    """
    # LZU: boxes stay uniform; the image's zoom is the feature grid
    grid: ZoomGrid = sample.get('zoom_feature_grid', sample.zoom_grid)
    frame = ZoomFrame.of_meta(sample.metainfo['zoom_source_meta'])
    canvas = tensor_to_image(grid.warp(pixels[None].float().to(
        grid.grid.device))[0])
    warped = grid.to_zoomed([frame.from_original(
        torch.from_numpy(gt).float())])[0]
    return [draw_boxes(canvas, warped, (0, 255, 0)),
            heat_map_with_bar(grid.pixel_magnification(0), vmin=0.0,
                              vmax=3.0, label='magnification (x uniform)',
                              size=PICTURE_CELL)]


def frame_picture(image: np.ndarray, outputs: Dict[str, tuple],
                  score_thr: float = 0.3, iou_thr: float = 0.5
                  ) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
    """One frame's grid of panels.

    Args:
        image: the frame, BGR uint8, original pixels.
        outputs: per row, ``(sample, pixels)``: its prediction (boxes in
            original pixels, ``gt_instances`` in original pixels) and the
            ``(C, H, W)`` image it was given.
        score_thr: the score a prediction needs to count.
        iou_thr: the IoU a prediction needs to find a GT box.

    Returns:
        The picture and each row's ``(N,)`` found flags of the GT boxes.
    """
    first = next(iter(outputs.values()))[0]
    gt = _boxes(first.gt_instances)
    predictions = {}
    for name, (sample, _) in outputs.items():
        keep = (sample.pred_instances.scores >= score_thr).cpu()
        predictions[name] = (_boxes(sample.pred_instances)[keep.numpy()],
                             sample.pred_instances.scores[keep].cpu())
    panels, titles, found = found_missed_panels(
        image, gt, predictions, CROP_SIZE, CROP_SCALE, iou_thr)
    for name, (sample, pixels) in outputs.items():
        if 'zoom_grid' not in sample:
            continue
        panels += zoom_panels(sample, pixels, gt)
        titles += [f'{name}: canvas + warped GT',
                   f'{name}: magnification (0-3x)']
    return panel_grid(panels, titles, columns=3, cell=PICTURE_CELL), found


def draw_pictures(models: Dict[str, Tuple[torch.nn.Module, object]],
                  out_dir: str, count: int, split: str,
                  score_thr: float = 0.3) -> List[str]:
    """PNGs of the first ``count`` frames of a split (:func:`frame_picture`
    each), written to ``out_dir/<split>_<index>.png``.

    Args:
        models: per row, its detector (in eval mode, the box-warp hook
            attached with ``keep_grid=True``) and the dataset to draw.
        out_dir: the folder of the pictures.
        count: how many frames.
        split: the split's name, for the file names.
        score_thr: the score a prediction needs to count.

    Returns:
        The paths written.
    """
    os.makedirs(out_dir, exist_ok=True)
    first_dataset = next(iter(models.values()))[1]
    paths = []
    for index in range(min(count, len(first_dataset))):
        outputs = {}
        for name, (model, dataset) in models.items():
            item = dataset[index]
            with torch.no_grad():
                outputs[name] = (model.test_step(pseudo_collate([item]))[0],
                                 item['inputs'])
        image = cv2.imread(next(iter(outputs.values()))[0].img_path)
        picture, _ = frame_picture(image, outputs, score_thr)
        path = osp.join(out_dir, f'{split}_{index:03d}.png')
        cv2.imwrite(path, picture)
        paths.append(path)
    return paths
