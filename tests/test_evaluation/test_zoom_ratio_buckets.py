"""ZoomRatioMetric's box ratio (``ZRbox_*``), its size buckets and its
error path, on a grid whose box ratio is known in closed form."""
import pytest
import torch

import zoomdet_mm  # noqa: F401  (registers the metric)
from mmdet.registry import METRICS
from zoomdet_mm.structures import ZoomGrid


def affine_zoom() -> ZoomGrid:
    """``T(p) = (15 + 1.25 x, 20 + 1.875 y)`` from a 40 x 60 canvas into a
    100 x 120 source (the uniform resize: 2 x 2.5 source px per canvas px):
    every box inside the shown ``[15, 90] x [20, 95]`` has the box ratio
    ``(2 * 2.5) / (1.25 * 1.875) = 32 / 15``."""
    ys, xs = torch.meshgrid(torch.arange(40.0) + 0.5,
                            torch.arange(60.0) + 0.5, indexing='ij')
    grid = torch.stack([15 + 1.25 * xs, 20 + 1.875 * ys], dim=-1)[None]
    return ZoomGrid(grid, (100, 120), (40, 60))


ZOOMED = 32 / 15


def test_box_ratios_are_bucketed_by_original_area():
    """Original boxes at twice the source (``scale_factor`` 0.5): a small
    one, a medium one, one of exactly 32^2 (medium: the edges are
    half-open), a large one; a second sample without a zoom counts 1.0."""
    metric = METRICS.build(dict(type='ZoomRatioMetric'))
    original = torch.tensor([[40., 50., 60., 70.],      # 400 px^2: small
                             [100., 80., 140., 120.],   # 1600: medium
                             [120., 140., 152., 172.],  # 1024: medium
                             [60., 60., 160., 160.]])   # 10000: large
    metric.process({}, [dict(gt_instances=dict(bboxes=original),
                             zoom_grid=affine_zoom(),
                             scale_factor=(0.5, 0.5))])
    metric.process({}, [dict(gt_instances=dict(
        bboxes=torch.tensor([[0., 0., 10., 10.]])))])
    result = metric.compute_metrics(metric.results)
    assert result['ZRbox_s'] == pytest.approx((ZOOMED + 1.0) / 2, rel=1e-5)
    assert result['ZRbox_m'] == pytest.approx(ZOOMED, rel=1e-5)
    assert result['ZRbox_l'] == pytest.approx(ZOOMED, rel=1e-5)
    assert result['ZRbox'] == pytest.approx((4 * ZOOMED + 1.0) / 5,
                                            rel=1e-5)
    # the mask ratio of the same boxes: the zoom's, not the box ratio's
    # (they agree inside a box, to its edge band)
    assert result['ZR_m'] == pytest.approx(ZOOMED, rel=0.05)
    assert result['ZR_m'] != result['ZRbox_m']


def test_hook_ratios_are_read_as_given_and_checked_against_the_gt():
    """Ratios computed by the hook (``zoom_gt_ratios``) are used as they
    are; a count that does not match the GT is an error naming the cause."""
    metric = METRICS.build(dict(type='ZoomRatioMetric'))
    boxes = torch.tensor([[0., 0., 10., 10.], [0., 0., 50., 50.]])
    metric.process({}, [dict(gt_instances=dict(bboxes=boxes),
                             zoom_gt_ratios=dict(
                                 mask=torch.tensor([1.5, 0.5]),
                                 box=torch.tensor([3.0, 0.25])))])
    result = metric.compute_metrics(metric.results)
    assert (result['ZR_s'], result['ZR_m'], result['ZR_l']) == (
        1.5, 0.5, -1.0)
    assert (result['ZRbox_s'], result['ZRbox_m'], result['ZRbox']) == (
        3.0, 0.25, 1.625)
    for key in ('mask', 'box'):
        ratios = dict(mask=torch.ones(2), box=torch.ones(2))
        ratios[key] = torch.ones(3)
        with pytest.raises(ValueError, match='the GT changed after the '
                           'box-warp hook'):
            metric.process({}, [dict(gt_instances=dict(bboxes=boxes),
                                     zoom_gt_ratios=ratios)])
