"""Drawing helpers (numpy / OpenCV, BGR uint8 images, xyxy pixel boxes)."""
from typing import Optional, Sequence, Tuple

import cv2
import numpy as np
import torch

Color = Tuple[int, int, int]


def draw_boxes(image: np.ndarray, boxes, color: Color = (0, 255, 0),
               thickness: int = 1) -> np.ndarray:
    """A copy of ``image`` with ``(N, 4)`` xyxy boxes drawn on it."""
    out = image.copy()
    boxes = boxes.detach().cpu().numpy() if isinstance(
        boxes, torch.Tensor) else np.asarray(boxes)
    for x1, y1, x2, y2 in boxes.reshape(-1, 4):
        cv2.rectangle(out, (int(round(x1)), int(round(y1))),
                      (int(round(x2)) - 1, int(round(y2)) - 1), color,
                      thickness)
    return out


def colorize(values, vmax: Optional[float] = None) -> np.ndarray:
    """``(h, w)`` non-negative values -> a BGR heat map (0 dark, ``vmax``
    bright; default: the maximum)."""
    values = values.detach().cpu().numpy() if isinstance(
        values, torch.Tensor) else np.asarray(values)
    top = float(values.max()) if vmax is None else vmax
    scaled = np.clip(values / max(top, 1e-12), 0, 1)
    return cv2.applyColorMap((255 * scaled).astype(np.uint8),
                             cv2.COLORMAP_INFERNO)


def side_by_side(images: Sequence[np.ndarray], titles: Sequence[str],
                 height: int = 360) -> np.ndarray:
    """Images scaled to one height, titled, in a row."""
    panels = []
    for image, title in zip(images, titles):
        scale = height / image.shape[0]
        panel = cv2.resize(image, (int(round(image.shape[1] * scale)),
                                   height), interpolation=cv2.INTER_NEAREST)
        bar = np.full((24, panel.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, title, (4, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(np.concatenate([bar, panel], axis=0))
        panels.append(np.full((height + 24, 6, 3), 255, np.uint8))
    return np.concatenate(panels[:-1], axis=1)


def densest_window(boxes: np.ndarray, image_shape: Tuple[int, int],
                   size: Tuple[int, int]) -> Tuple[int, int, int, int]:
    """The ``(x0, y0, x1, y1)`` window of ``size`` ``(w, h)`` (clipped to
    the ``(h, w)`` image) that holds the most ``(N, 4)`` xyxy box centres,
    centred on one of them where the image allows; the top-left corner for
    no boxes."""
    h, w = image_shape
    cw, ch = min(size[0], w), min(size[1], h)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if len(boxes) == 0:
        return 0, 0, cw, ch
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    inside = (np.abs(centres[:, None] - centres[None]) <
              [cw / 2, ch / 2]).all(axis=-1).sum(axis=1)
    best = centres[int(np.argmax(inside))]
    x0 = int(np.clip(best[0] - cw / 2, 0, w - cw))
    y0 = int(np.clip(best[1] - ch / 2, 0, h - ch))
    return x0, y0, x0 + cw, y0 + ch


def crop(image: np.ndarray, boxes, window: Tuple[int, int, int, int],
         scale: int = 1) -> Tuple[np.ndarray, np.ndarray]:
    """``window`` of ``image`` enlarged ``scale`` times (nearest, so pixels
    stay visible) and the ``(N, 4)`` xyxy boxes in its coordinates."""
    x0, y0, x1, y1 = window
    part = cv2.resize(image[y0:y1, x0:x1], None, fx=scale, fy=scale,
                      interpolation=cv2.INTER_NEAREST)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return part, (boxes - [x0, y0, x0, y0]) * scale
