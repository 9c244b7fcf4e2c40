"""Which GT boxes each row found or missed, and the crop where the rows
differ most, on fake detections with known answers."""
import numpy as np
import pytest

from zoomdet_mm.visualization import (FOUND_COLOR, MISSED_COLOR,
                                      disagreement, disagreement_window,
                                      draw_found_missed, found_gt,
                                      found_missed_panels)


def _boxes(centres, half: float = 4.0) -> np.ndarray:
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    return np.concatenate([c - half, c + half], axis=1)


def test_found_gt_matches_by_score_each_gt_once():
    gt = np.array([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10.]])
    # IoU of [0, 0, 10, 5] with gt 0 is exactly 0.5: found (inclusive)
    assert found_gt(gt, [[0, 0, 10, 5]]).tolist() == [True, False, False]
    assert found_gt(gt, [[0, 0, 10, 4.9]]).tolist() == [False] * 3
    # COCO's order: the higher score matches first. The 0.9 prediction
    # takes box a (IoU 0.82, b 0.54); the 0.2 one then finds a taken and b
    # below 0.5. Matched in the given order, both boxes would be found.
    pair = np.array([[0, 0, 10, 10], [4, 0, 14, 10.]])
    low_then_high = [[0, 0, 10, 10], [1, 0, 11, 10]]
    assert found_gt(pair, low_then_high, scores=[0.2, 0.9]).tolist() == [
        True, False]
    assert found_gt(pair, low_then_high).tolist() == [True, True]
    # a prediction between gt 1 and 2 overlapping neither enough
    assert found_gt(gt, [[25, 0, 45, 10]]).tolist() == [False] * 3
    assert found_gt(gt, np.zeros((0, 4))).tolist() == [False] * 3
    assert found_gt(np.zeros((0, 4)), gt).shape == (0, )


def test_disagreement_is_found_by_some_missed_by_others():
    a = np.array([True, True, False, False])
    b = np.array([True, False, True, False])
    assert disagreement([a, b]).tolist() == [False, True, True, False]
    assert disagreement([a]).tolist() == [False] * 4


def test_the_crop_is_where_the_rows_differ_not_the_densest_cluster():
    rng = np.random.default_rng(0)
    # a dense cluster both rows find, and three boxes far from it that
    # only the zoom row finds
    cluster = _boxes(rng.normal((100, 100), 10, (12, 2)))
    apart = _boxes([(500, 300), (520, 310), (540, 290)])
    gt = np.concatenate([cluster, apart])
    uniform = np.array([True] * 12 + [False] * 3)
    zoom = np.ones(15, dtype=bool)
    size = (128, 96)
    x0, y0, x1, y1 = disagreement_window(gt, [uniform, zoom], (480, 640),
                                         size)
    assert (x1 - x0, y1 - y0) == size
    centres = (gt[:, :2] + gt[:, 2:]) / 2
    inside = ((centres[:, 0] >= x0) & (centres[:, 0] < x1)
              & (centres[:, 1] >= y0) & (centres[:, 1] < y1))
    assert inside[12:].all() and not inside[:12].any()
    # where the rows agree on every box: the densest window of the GT
    x0, y0, x1, y1 = disagreement_window(gt, [zoom, zoom], (480, 640), size)
    assert (centres[:12, 0] >= x0).all() and (centres[:12, 0] < x1).all()


def test_panels_draw_found_green_missed_red_on_the_chosen_crop():
    image = np.zeros((240, 320, 3), np.uint8)
    gt = _boxes([(40, 40), (250, 180), (270, 190)], half=6)
    # uniform finds only the first box; the zoom row finds all three
    predictions = dict(
        uniform=(gt[:1] + 0.5, np.array([0.9])),
        zoomdet=(gt + 0.5, np.array([0.8, 0.7, 0.6])))
    panels, titles, found = found_missed_panels(image, gt, predictions,
                                                (64, 48), scale=2)
    assert found['uniform'].tolist() == [True, False, False]
    assert found['zoomdet'].tolist() == [True, True, True]
    assert len(panels) == 3 and all(p.shape == (96, 128, 3) for p in panels)
    assert 'uniform: 1 found (green), 2 missed (red)' in titles[1]
    assert 'crop 0/2' in titles[1] and 'crop 2/2' in titles[2]
    # the crop holds the two boxes the rows disagree on: uniform's panel
    # shows them red, the zoom row's green
    for panel, colour, absent in ((panels[1], MISSED_COLOR, FOUND_COLOR),
                                  (panels[2], FOUND_COLOR, MISSED_COLOR)):
        pixels = panel.reshape(-1, 3)
        assert (pixels == colour).all(axis=1).sum() > 40
        assert not (pixels == absent).all(axis=1).any()


def test_draw_found_missed_needs_one_flag_per_box():
    image = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match='one flag per box'):
        draw_found_missed(image, np.zeros((2, 4)), np.array([True]))
