"""Which GT boxes each detector found and which it missed, side by side.

A GT box is *found* by a detector when one of its predictions matches it at
IoU >= ``iou_thr``, matched as COCO matches (predictions by descending
score, each to the best still unmatched GT box). The crop shown is where
the detectors disagree most: the window holding the most GT boxes found by
some and missed by others. Images are BGR uint8, boxes ``(N, 4)`` xyxy in
the image's pixels.
"""
from typing import Dict, List, Sequence, Tuple

import numpy as np
import torch
from mmdet.structures.bbox import bbox_overlaps

from .zoom_pictures import crop, densest_window, draw_boxes

Color = Tuple[int, int, int]
FOUND_COLOR: Color = (0, 200, 0)  # green
MISSED_COLOR: Color = (0, 0, 255)  # red
#: GT boxes the detectors disagree on, in the GT panel.
DIFFER_COLOR: Color = (0, 215, 255)  # yellow
OTHER_COLOR: Color = (255, 255, 255)  # the rest of the GT


def _array(boxes) -> np.ndarray:
    if isinstance(boxes, torch.Tensor):
        boxes = boxes.detach().cpu().numpy()
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def _array_1d(values) -> np.ndarray:
    if isinstance(values, torch.Tensor):
        values = values.detach().cpu().numpy()
    return np.asarray(values, dtype=np.float64).reshape(-1)


def found_gt(gt, predictions, scores=None,
             iou_thr: float = 0.5) -> np.ndarray:
    """``(N,)`` bool: whether each GT box is matched by a prediction.

    Args:
        gt: ``(N, 4)`` xyxy GT boxes.
        predictions: ``(M, 4)`` xyxy predicted boxes, same pixels.
        scores: ``(M,)`` their scores (the matching order, highest
            first); ``None``: the given order.
        iou_thr: the IoU a match needs (inclusive).
    """
    gt, predictions = _array(gt), _array(predictions)
    found = np.zeros(len(gt), dtype=bool)
    if len(gt) == 0 or len(predictions) == 0:
        return found
    order = np.arange(len(predictions)) if scores is None else np.argsort(
        -_array_1d(scores), kind='stable')
    iou = bbox_overlaps(torch.from_numpy(predictions[order]),
                        torch.from_numpy(gt)).numpy()
    for row in iou:
        row = np.where(found, -1.0, row)  # each GT box matched once
        best = int(np.argmax(row))
        if row[best] >= iou_thr:
            found[best] = True
    return found


def disagreement(found: Sequence[np.ndarray]) -> np.ndarray:
    """``(N,)`` bool: GT boxes found by some of the detectors and missed by
    others (``found``: one ``(N,)`` flag array per detector)."""
    stacked = np.stack([np.asarray(f, dtype=bool) for f in found])
    return stacked.any(axis=0) & ~stacked.all(axis=0)


def disagreement_window(gt, found: Sequence[np.ndarray],
                        image_shape: Tuple[int, int],
                        size: Tuple[int, int]) -> Tuple[int, int, int, int]:
    """The ``(x0, y0, x1, y1)`` window of ``size`` ``(w, h)`` (inside the
    ``(h, w)`` image) holding the most centres of GT boxes the detectors
    disagree on; where they agree on every box, the densest window of all
    GT boxes (:func:`densest_window`)."""
    gt = _array(gt)
    differ = disagreement(found) if len(found) else np.zeros(len(gt), bool)
    return densest_window(gt[differ] if differ.any() else gt, image_shape,
                          size)


def centres_in(boxes, window: Tuple[int, int, int, int]) -> np.ndarray:
    """``(N,)`` bool: box centres inside the half-open ``window``."""
    boxes = _array(boxes)
    x0, y0, x1, y1 = window
    cx = (boxes[:, 0] + boxes[:, 2]) / 2
    cy = (boxes[:, 1] + boxes[:, 3]) / 2
    return (cx >= x0) & (cx < x1) & (cy >= y0) & (cy < y1)


def draw_found_missed(image: np.ndarray, gt, found: np.ndarray,
                      thickness: int = 1) -> np.ndarray:
    """A copy of ``image`` with the found GT boxes in :data:`FOUND_COLOR`
    and the missed ones in :data:`MISSED_COLOR`."""
    gt, found = _array(gt), np.asarray(found, dtype=bool)
    if len(found) != len(gt):
        raise ValueError(f'draw_found_missed got {len(gt)} GT boxes but '
                         f'{len(found)} found flags: one flag per box')
    out = draw_boxes(image, gt[~found], MISSED_COLOR, thickness)
    return draw_boxes(out, gt[found], FOUND_COLOR, thickness)


def found_missed_panels(
        image: np.ndarray, gt, predictions: Dict[str, tuple],
        window_size: Tuple[int, int], scale: int = 2, iou_thr: float = 0.5,
        thickness: int = 2) -> Tuple[List[np.ndarray], List[str],
                                     Dict[str, np.ndarray]]:
    """The GT panel and one panel per detector on the crop where the
    detectors disagree most, enlarged ``scale`` times.

    Args:
        image: the frame, BGR uint8.
        gt: ``(N, 4)`` xyxy GT boxes in its pixels.
        predictions: per detector name, ``(boxes, scores)``: ``(M, 4)``
            xyxy boxes in the frame's pixels and their ``(M,)`` scores
            (those to count: filter by score first).
        window_size: ``(w, h)`` of the crop in frame pixels.
        scale: enlargement of the crop.
        iou_thr: the IoU a match needs.
        thickness: of the box lines, in the enlarged crop's pixels.

    Returns:
        The panels, their titles (the counts: in the frame and in the
        crop) and each detector's ``(N,)`` found flags.
    """
    gt = _array(gt)
    found = {name: found_gt(gt, boxes, scores, iou_thr)
             for name, (boxes, scores) in predictions.items()}
    window = disagreement_window(gt, list(found.values()), image.shape[:2],
                                 window_size)
    part, shown = crop(image, gt, window, scale)
    inside = centres_in(gt, window)
    differ = disagreement(list(found.values())) if found else np.zeros(
        len(gt), bool)
    panels = [draw_boxes(draw_boxes(part, shown[~differ], OTHER_COLOR,
                                    thickness), shown[differ], DIFFER_COLOR,
                         thickness)]
    titles = [f'GT: {len(gt)} objects, {int(differ.sum())} the rows '
              f'disagree on (yellow); crop x{scale}']
    for name, flags in found.items():
        panels.append(draw_found_missed(part, shown, flags, thickness))
        titles.append(f'{name}: {int(flags.sum())} found (green), '
                      f'{int((~flags).sum())} missed (red) at IoU '
                      f'{iou_thr:g}; crop {int(flags[inside].sum())}/'
                      f'{int(inside.sum())}')
    return panels, titles, found


__all__ = [
    'FOUND_COLOR', 'MISSED_COLOR', 'DIFFER_COLOR', 'found_gt',
    'disagreement', 'disagreement_window', 'centres_in', 'draw_found_missed',
    'found_missed_panels'
]
