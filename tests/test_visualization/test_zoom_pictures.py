"""The crop helpers of the pictures: the densest window and its boxes."""
import numpy as np

from zoomdet_mm.visualization import crop, densest_window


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
