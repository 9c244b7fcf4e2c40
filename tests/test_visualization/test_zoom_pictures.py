"""The picture helpers: the densest window and its boxes, the panel grid,
colour bars and heat maps."""
import cv2
import numpy as np
import pytest
import torch

from zoomdet_mm.visualization import (colorize, colour_bar, crop,
                                      densest_window, heat_map_with_bar,
                                      panel_grid)

TITLE_BAR, GUTTER = 24, 6  # px, the layout panel_grid promises
INFERNO = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None],
                            cv2.COLORMAP_INFERNO)[:, 0]


def centres_inside(boxes: np.ndarray, window) -> int:
    x0, y0, x1, y1 = window
    c = (boxes[:, :2] + boxes[:, 2:]) / 2
    return int(((c[:, 0] >= x0) & (c[:, 0] < x1) & (c[:, 1] >= y0)
                & (c[:, 1] < y1)).sum())


def test_densest_window_holds_the_cluster():
    rng = np.random.default_rng(0)
    scattered = rng.uniform(0, 1000, (10, 2))
    cluster = rng.normal((700, 300), 15, (12, 2))
    xy = np.concatenate([scattered, cluster])
    boxes = np.concatenate([xy - 3, xy + 3], axis=1)
    window = densest_window(boxes, (800, 1000), (200, 150))
    assert window[2] - window[0] == 200 and window[3] - window[1] == 150
    assert centres_inside(boxes[10:], window) == 12
    # brute force over every window centred on a box centre
    best = max(centres_inside(boxes, (x - 100, y - 75, x + 100, y + 75))
               for x, y in xy)
    assert centres_inside(boxes, window) >= best - 1  # half-open edges


def test_window_stays_in_the_image_and_crop_moves_the_boxes():
    boxes = np.array([[2.0, 3.0, 6.0, 9.0]])
    window = densest_window(boxes, (50, 60), (40, 100))
    assert window == (0, 0, 40, 50)
    image = np.arange(50 * 60 * 3, dtype=np.uint8).reshape(50, 60, 3)
    part, moved = crop(image, boxes, (1, 2, 11, 12), scale=3)
    assert part.shape == (30, 30, 3)
    assert np.array_equal(part[::3, ::3], image[2:12, 1:11])
    assert np.allclose(moved, [[3.0, 3.0, 15.0, 21.0]])
    assert densest_window(np.zeros((0, 4)), (50, 60), (20, 10)) == (
        0, 0, 20, 10)


def test_panel_grid_layout_of_seven_panels_in_three_columns():
    colours = [(20 * i + 10, 30, 200 - 20 * i) for i in range(7)]
    images = []
    for colour in colours:
        image = np.full((3, 4, 3), colour, np.uint8)  # 4:3 like the cell
        image[0, 0] = (1, 2, 3)  # a marker pixel in each panel's corner
        images.append(image)
    grid = panel_grid(images, [f'panel {i}' for i in range(7)], columns=3,
                      cell=(480, 360))
    assert grid.shape == (3 * (360 + TITLE_BAR) + 2 * GUTTER,
                          3 * 480 + 2 * GUTTER, 3)
    for i, colour in enumerate(colours):
        x0 = (i % 3) * (480 + GUTTER)
        y0 = (i // 3) * (360 + TITLE_BAR + GUTTER) + TITLE_BAR
        # enlarged 120 times, nearest: the marker is a whole 120 px block
        assert (grid[y0:y0 + 120, x0:x0 + 120] == (1, 2, 3)).all(), i
        assert (grid[y0:y0 + 120, x0 + 120:x0 + 480] == colour).all(), i
        assert (grid[y0 + 120:y0 + 360, x0:x0 + 480] == colour).all(), i
        title = grid[y0 - TITLE_BAR:y0, x0:x0 + 480]
        assert (title < 128).any() and (title == 255).mean() > 0.8, i
    # gutters and the two unused cells of the last row stay white
    assert (grid[:, 480:480 + GUTTER] == 255).all()
    assert (grid[384:384 + GUTTER] == 255).all()
    assert (grid[2 * 390:, 480:] == 255).all()


def test_panel_grid_keeps_the_aspect_ratio():
    rng = np.random.default_rng(1)
    wide = rng.integers(0, 200, (100, 200, 3), dtype=np.uint8)  # 2:1
    grid = panel_grid([wide], ['wide'], cell=(480, 360))
    assert grid.shape == (TITLE_BAR + 360, 480, 3)
    area = grid[TITLE_BAR:]
    # 2:1 in a 4:3 cell: 480 x 240, letterboxed by 60 white rows each side
    assert (area[:60] == 255).all() and (area[300:] == 255).all()
    assert np.array_equal(area[60:300], cv2.resize(
        wide, (480, 240), interpolation=cv2.INTER_NEAREST))
    # a tall image is shrunk (area-averaged) and pillarboxed
    tall = rng.integers(0, 200, (400, 100, 3), dtype=np.uint8)
    area = panel_grid([tall], ['tall'], cell=(480, 360))[TITLE_BAR:]
    assert (area[:, :195] == 255).all() and (area[:, 285:] == 255).all()
    assert np.array_equal(area[:, 195:285], cv2.resize(
        tall, (90, 360), interpolation=cv2.INTER_AREA))


def test_panel_grid_rejects_bad_input():
    image = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ValueError, match='2 images but 1 titles'):
        panel_grid([image, image], ['one'])
    with pytest.raises(ValueError, match='at least one image'):
        panel_grid([], [])


def old_colorize(values: np.ndarray, vmax=None) -> np.ndarray:
    """``colorize`` as it was before ``vmin``."""
    top = float(values.max()) if vmax is None else vmax
    scaled = np.clip(values / max(top, 1e-12), 0, 1)
    return cv2.applyColorMap((255 * scaled).astype(np.uint8),
                             cv2.COLORMAP_INFERNO)


def test_colorize_without_vmin_is_unchanged():
    rng = np.random.default_rng(2)
    values = rng.uniform(0, 5, (37, 53))
    assert np.array_equal(colorize(values), old_colorize(values))
    assert np.array_equal(colorize(values, 4.0), old_colorize(values, 4.0))
    tensor = torch.from_numpy(values).float()
    assert np.array_equal(colorize(tensor, vmax=4.0),
                          old_colorize(values.astype(np.float32), 4.0))
    counts = rng.integers(0, 9, (5, 7))
    assert np.array_equal(colorize(counts), old_colorize(counts))


def test_colorize_with_vmin_maps_it_to_the_darkest_colour():
    values = np.array([[0.5, 0.2, 1.75, 3.0, 4.0]])
    heat = colorize(values, vmax=3.0, vmin=0.5)[0]
    assert int(np.argmin(INFERNO.astype(int).sum(axis=1))) == 0
    assert (heat[0] == INFERNO[0]).all() and (heat[1] == INFERNO[0]).all()
    assert (heat[2] == INFERNO[127]).all()  # halfway: 127.5 -> 127
    assert (heat[3] == INFERNO[255]).all() and (heat[4] == INFERNO[255]).all()


def test_colour_bar_ends_and_ticks():
    bar = colour_bar(0.5, 2.5, 300, width=16,
                     label='magnification (x uniform)')
    assert bar.shape[0] == 300 and bar.shape[1] > 16 + 30
    top = colorize(np.array([[2.5]]), vmax=2.5, vmin=0.5)[0, 0]
    bottom = colorize(np.array([[0.5]]), vmax=2.5, vmin=0.5)[0, 0]
    assert (bar[0, :16] == top).all() and (bar[-1, :16] == bottom).all()
    assert (top == INFERNO[255]).all() and (bottom == INFERNO[0]).all()
    grey = cv2.cvtColor(bar[:, 8:9], cv2.COLOR_BGR2GRAY)[:, 0]
    assert grey[0] > grey[150] > grey[-1]  # brighter upwards
    # tick marks at 0.5, 1.0, ... 2.5: rows (2.5 - v) / 2 * 299
    ticks = np.flatnonzero(bar[:, 17].max(axis=1) < 64)
    assert ticks.tolist() == [0, 75, 150, 224, 299]
    assert (bar[:, 24:] < 128).any()  # the tick labels and the label
    assert not (bar[:, :16] == 255).all(axis=-1).any()  # no text on it


def test_colour_bar_small_and_bad():
    bar = colour_bar(0.0, 40.0, 40, label='offset (source px)')
    assert bar.shape[0] == 40
    ticks = np.flatnonzero(bar[:, 17].max(axis=1) < 64)
    assert 2 <= len(ticks) <= 3  # fewer ticks where they would overlap
    with pytest.raises(ValueError, match='vmax > vmin'):
        colour_bar(1.0, 1.0, 100)


def bump(h: int, w: int) -> np.ndarray:
    """A smooth 2D bump from 0.5 (corners) to 2.5 (centre)."""
    y, x = np.mgrid[0:h, 0:w]
    r2 = ((x - w / 2) / (w / 3))**2 + ((y - h / 2) / (h / 3))**2
    return 0.5 + 2.0 * np.exp(-r2)


def test_heat_map_with_bar():
    values = bump(60, 80)
    picture = heat_map_with_bar(values, vmin=0.5, label='magnification')
    assert picture.shape[0] == 60 and picture.shape[1] > 80 + GUTTER + 16
    assert np.array_equal(picture[:, :80],
                          colorize(values, vmax=values.max(), vmin=0.5))
    assert (picture[:, 80:80 + GUTTER] == 255).all()
    strip = picture[:, 80 + GUTTER:80 + GUTTER + 16]
    assert (strip[0] == INFERNO[255]).all()
    assert (strip[-1] == INFERNO[0]).all()
    # vmin defaults to 0, as colorize's; size scales the map to fit
    picture = heat_map_with_bar(torch.from_numpy(values), vmax=4.0,
                                label='offset', size=(480, 360))
    h, w = picture.shape[:2]
    assert w == 480 and h <= 360  # the map + bar fill the width
    heat_w = w - GUTTER - colour_bar(0.0, 4.0, h, label='offset').shape[1]
    assert abs(heat_w / h - 4 / 3) < 0.01 and heat_w > 4 * 80
    assert np.array_equal(picture[:, :heat_w], cv2.resize(
        colorize(values, vmax=4.0), (heat_w, h),
        interpolation=cv2.INTER_NEAREST))
