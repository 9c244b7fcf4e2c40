"""Drawing helpers (numpy / OpenCV, BGR uint8 images, xyxy pixel boxes)."""
from typing import List, Optional, Sequence, Tuple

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


def colorize(values, vmax: Optional[float] = None,
             vmin: float = 0.0) -> np.ndarray:
    """``(h, w)`` values -> a BGR heat map (``vmin`` dark, ``vmax`` bright;
    default: the maximum; values outside are clipped)."""
    values = values.detach().cpu().numpy() if isinstance(
        values, torch.Tensor) else np.asarray(values)
    top = float(values.max()) if vmax is None else vmax
    # ``values - 0.0`` is exact: the default vmin=0 maps as ``values / top``
    scaled = np.clip((values - vmin) / max(top - vmin, 1e-12), 0, 1)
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


# ----------------------------------------------------------------------
# readable pictures: a grid of panels and heat maps with a colour bar
# ----------------------------------------------------------------------
TITLE_BAR = 24  # px, as in side_by_side
GUTTER = 6  # px of white between grid cells
FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)


def _as_bgr(image: np.ndarray) -> np.ndarray:
    """``image`` as a 3-channel uint8 array (grey images are replicated)."""
    image = np.asarray(image)
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError('panel_grid wants (h, w, 3) or (h, w) uint8 '
                         f'images, got {image.dtype} {image.shape}')
    return image


def _fit(image: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """``image`` scaled to the largest size inside ``size`` ``(w, h)`` with
    its aspect ratio kept."""
    h, w = image.shape[:2]
    scale = min(size[0] / w, size[1] / h)
    new = (min(size[0], max(1, int(round(w * scale)))),
           min(size[1], max(1, int(round(h * scale)))))
    if new == (w, h):
        return image
    # nearest keeps enlarged pixels visible; area averages when shrinking
    # instead of dropping thin lines such as 1 px boxes
    return cv2.resize(image, new, interpolation=cv2.INTER_NEAREST
                      if scale > 1 else cv2.INTER_AREA)


def _title_bar(title: str, width: int) -> np.ndarray:
    """A white ``TITLE_BAR`` x ``width`` strip with ``title`` in black,
    its font shrunk (down to 0.35) where the title would not fit."""
    bar = np.full((TITLE_BAR, width, 3), 255, np.uint8)
    text_w = cv2.getTextSize(title, FONT, 0.5, 1)[0][0]
    font_scale = max(0.35, min(0.5, 0.5 * (width - 8) / max(text_w, 1)))
    cv2.putText(bar, title, (4, 17), FONT, font_scale, BLACK, 1,
                cv2.LINE_AA)
    return bar


def panel_grid(images: Sequence[np.ndarray], titles: Sequence[str],
               columns: int = 3,
               cell: Tuple[int, int] = (480, 360)) -> np.ndarray:
    """Titled panels in a grid, row by row.

    Each image is scaled to fit inside ``cell`` ``(w, h)`` with its aspect
    ratio kept and centred on a white cell under a ``TITLE_BAR`` px title;
    cells are ``GUTTER`` px apart and unused cells of the last row stay
    white. Fewer images than ``columns`` give a single row of just them.

    Args:
        images: BGR (or grey) uint8 images.
        titles: one title per image.
        columns: cells per row.
        cell: ``(w, h)`` of an image's area in a cell, title bar excluded.

    Returns:
        A ``(rows * (h + TITLE_BAR) + (rows - 1) * GUTTER,
        columns * w + (columns - 1) * GUTTER, 3)`` uint8 image.
    """
    if len(images) == 0:
        raise ValueError('panel_grid needs at least one image')
    if len(images) != len(titles):
        raise ValueError(f'panel_grid got {len(images)} images but '
                         f'{len(titles)} titles')
    if columns < 1 or cell[0] < 1 or cell[1] < 1:
        raise ValueError(f'panel_grid needs columns >= 1 and a positive '
                         f'cell, got columns={columns}, cell={cell}')
    cw, ch = cell
    columns = min(columns, len(images))
    rows = -(-len(images) // columns)
    step_x, step_y = cw + GUTTER, ch + TITLE_BAR + GUTTER
    out = np.full((rows * step_y - GUTTER, columns * step_x - GUTTER, 3),
                  255, np.uint8)
    for i, (image, title) in enumerate(zip(images, titles)):
        x0, y0 = (i % columns) * step_x, (i // columns) * step_y
        out[y0:y0 + TITLE_BAR, x0:x0 + cw] = _title_bar(title, cw)
        panel = _fit(_as_bgr(image), cell)
        ph, pw = panel.shape[:2]
        px, py = x0 + (cw - pw) // 2, y0 + TITLE_BAR + (ch - ph) // 2
        out[py:py + ph, px:px + pw] = panel
    return out


def _nice_ticks(vmin: float, vmax: float, count: int) -> np.ndarray:
    """About ``count`` round values (steps of 1, 2, 2.5 or 5 times a power
    of ten) inside ``[vmin, vmax]``; just ``vmin`` for an empty range."""
    span = vmax - vmin
    if not span > 0 or count < 2:
        return np.array([vmin])
    best = None
    magnitude = 10.0**np.floor(np.log10(span / (count - 1)))
    for base in (0.1, 1.0, 10.0):
        for mantissa in (1.0, 2.0, 2.5, 5.0):
            step = mantissa * base * magnitude
            first = np.ceil(vmin / step - 1e-9) * step
            ticks = np.arange(first, vmax + step * 1e-9, step)
            ticks = ticks[(ticks >= vmin - step * 1e-9)
                          & (ticks <= vmax + step * 1e-9)]
            # closest to the asked count; on ties the coarser step
            key = (abs(len(ticks) - count), -step)
            if len(ticks) >= 2 and (best is None or key < best[0]):
                best = key, ticks, step
    if best is None:
        return np.array([vmin, vmax])
    ticks, step = best[1], best[2]
    # no 0.30000000000000004; + 0.0 turns -0.0 (ceil of -1e-9) into 0.0
    return np.round(ticks / step) * step + 0.0


def _tick_text(ticks: np.ndarray) -> List[str]:
    """Tick labels with the fewest decimals (at least one, at most four)
    that tell them apart exactly."""
    for decimals in range(1, 5):
        if np.allclose(np.round(ticks, decimals), ticks, rtol=0,
                       atol=1e-9 * max(1.0, float(np.abs(ticks).max()))):
            break
    return [f'{t:.{decimals}f}' for t in ticks]


def colour_bar(vmin: float, vmax: float, height: int, width: int = 16,
               ticks: int = 5, label: str = '') -> np.ndarray:
    """A vertical colour bar of ``colorize``'s map, for its heat maps.

    The coloured strip fills columns ``[0, width)`` over the full
    ``height`` (top row ``vmax``, bottom row ``vmin``, exactly as
    ``colorize`` colours them); tick marks with labels at round values sit
    to its right and ``label``, if any, reads upwards along the right edge.

    Args:
        vmin: value of the bottom row.
        vmax: value of the top row.
        height: rows of the bar (the heat map's height).
        width: columns of the coloured strip.
        ticks: about how many labelled ticks (fewer where they would
            overlap).
        label: what the values are, e.g. ``'magnification (x uniform)'``.

    Returns:
        A ``(height, W, 3)`` uint8 BGR image on white, ``W`` as the text
        needs.
    """
    if height < 2 or width < 1:
        raise ValueError(f'colour_bar needs height >= 2 and width >= 1, got '
                         f'height={height}, width={width}')
    if not vmax > vmin:
        raise ValueError(f'colour_bar needs vmax > vmin, got vmin={vmin}, '
                         f'vmax={vmax}')
    font_scale, tick_len, pad = 0.5, 4, 3  # titles' size
    (_, text_h), _ = cv2.getTextSize('0.0', FONT, font_scale, 1)
    # whole labels only: at most one per text line of the bar
    count = max(2, min(ticks, height // (2 * text_h) + 1))
    values = _nice_ticks(vmin, vmax, count)
    texts = _tick_text(values)
    text_w = max(cv2.getTextSize(t, FONT, font_scale, 1)[0][0]
                 for t in texts)
    label_img = None
    if label:
        lw, lh = cv2.getTextSize(label, FONT, font_scale, 1)[0]
        label_scale = font_scale * min(1.0, (height - 4) / lw)
        (lw, lh), base = cv2.getTextSize(label, FONT, label_scale, 1)
        label_img = np.full((lh + base + 2, lw + 2, 3), 255, np.uint8)
        cv2.putText(label_img, label, (1, lh + 1), FONT, label_scale, BLACK,
                    1, cv2.LINE_AA)
        # reads bottom to top, the usual way for a colour bar's name
        label_img = cv2.rotate(label_img, cv2.ROTATE_90_COUNTERCLOCKWISE)
    text_x = width + tick_len + pad
    total = text_x + text_w + pad
    if label_img is not None:
        total += label_img.shape[1] + pad
    out = np.full((height, total, 3), 255, np.uint8)
    column = np.linspace(vmax, vmin, height)[:, None]  # exact end rows
    out[:, :width] = colorize(column, vmax=vmax, vmin=vmin)
    for value, text in zip(values, texts):
        y = int(round((vmax - value) / (vmax - vmin) * (height - 1)))
        cv2.line(out, (width, y), (width + tick_len - 1, y), BLACK, 1)
        # centred on its tick, pushed inside at the bar's ends
        base_y = int(np.clip(y + text_h // 2, text_h + 1, height - 2))
        cv2.putText(out, text, (text_x, base_y), FONT, font_scale, BLACK, 1,
                    cv2.LINE_AA)
    if label_img is not None:
        lh, lw = label_img.shape[:2]
        y0 = (height - lh) // 2
        x0 = total - pad - lw
        out[y0:y0 + lh, x0:x0 + lw] = label_img
    return out


def heat_map_with_bar(values, vmin: float = 0.0,
                      vmax: Optional[float] = None, label: str = '',
                      size: Optional[Tuple[int, int]] = None) -> np.ndarray:
    """``colorize(values, vmax, vmin)`` with its colour bar on the right.

    Args:
        values: ``(h, w)`` array or tensor.
        vmin: value of the darkest colour.
        vmax: value of the brightest colour; default: the maximum (a
            flat map at ``vmin`` gets ``vmin + 1`` so the bar has a range).
        label: the colour bar's label, e.g. ``'offset (source px)'``.
        size: if given (e.g. ``panel_grid``'s cell), the heat map is first
            scaled, aspect kept, so that map and bar fit in this ``(w, h)``:
            the bar's text is then drawn at the size it is shown at instead
            of being shrunk with the picture.

    Returns:
        A ``(h, w + GUTTER + bar width, 3)`` uint8 BGR image.
    """
    values = values.detach().cpu().numpy() if isinstance(
        values, torch.Tensor) else np.asarray(values)
    top = float(values.max()) if vmax is None else float(vmax)
    if not top > vmin:  # a flat map: still a readable, non-empty range
        top = vmin + 1.0
    heat = colorize(values, vmax=top, vmin=vmin)
    if size is not None:
        # the bar's width hardly depends on its height: measure it at the
        # tallest height it can get, fit the map into what is left
        bar_w = colour_bar(vmin, top, size[1], label=label).shape[1]
        heat = _fit(heat, (max(1, size[0] - GUTTER - bar_w), size[1]))
    bar = colour_bar(vmin, top, heat.shape[0], label=label)
    gap = np.full((heat.shape[0], GUTTER, 3), 255, np.uint8)
    return np.concatenate([heat, gap, bar], axis=1)
