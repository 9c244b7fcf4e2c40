"""ZoomFrame: the original <-> source <-> canvas chain of one image."""
import pytest
import torch
from zoom_fields import radial_zoom_offsets, random_boxes

from zoomdet_mm.structures import ZoomFrame, ZoomGrid

SCALE = (0.8333333333333334, 0.7291666666666666)  # as mmdet's Resize gives


def _grid() -> ZoomGrid:
    """A one-image zoom from a 40 x 56 source onto a 32 x 48 canvas."""
    offsets = radial_zoom_offsets((32, 48), [(-0.3, 0.2)], strength=0.4)
    return ZoomGrid.from_offsets(offsets, (40, 56), (32, 48))


def test_to_original_and_from_original_are_the_old_scale_arithmetic(gen):
    boxes = random_boxes(20, 40, 56, 1.0, 20.0, gen)
    sx, sy = SCALE
    frame = ZoomFrame(SCALE)
    # the hand-written sites it replaces, bitwise
    assert torch.equal(frame.to_original(boxes),
                       boxes / boxes.new_tensor([sx, sy, sx, sy]))
    assert torch.equal(frame.from_original(boxes),
                       boxes * boxes.new_tensor([sx, sy, sx, sy]))
    sizes = boxes[:, 2:] - boxes[:, :2]
    assert torch.equal(frame.to_original(sizes),
                       sizes / sizes.new_tensor([sx, sy]))
    wide = boxes.double()
    assert torch.equal(frame.to_original(wide),
                       wide / torch.tensor([sx, sy, sx, sy],
                                           dtype=torch.float64))
    assert frame.to_original(boxes).dtype == torch.float32


def test_the_two_directions_round_trip(gen):
    boxes = random_boxes(20, 40, 56, 1.0, 20.0, gen).double()
    frame = ZoomFrame(SCALE)
    torch.testing.assert_close(frame.to_original(frame.from_original(boxes)),
                               boxes, rtol=1e-15, atol=0)
    torch.testing.assert_close(frame.from_original(frame.to_original(boxes)),
                               boxes, rtol=1e-15, atol=0)
    # powers of two: exact
    exact = ZoomFrame((0.5, 4.0))
    assert torch.equal(exact.to_original(exact.from_original(boxes)), boxes)
    assert torch.equal(exact.from_original(boxes)[:, 1], boxes[:, 1] * 4)


def test_canvas_side_goes_through_the_grid_as_before(gen):
    grid = _grid()
    frame = ZoomFrame(SCALE, (48, 77), grid)
    sx, sy = SCALE
    canvas = random_boxes(12, 32, 48, 1.0, 12.0, gen)
    want = grid.to_source([canvas])[0]
    want = want / want.new_tensor([sx, sy, sx, sy])
    assert torch.equal(frame.canvas_to_original(canvas), want)
    original = random_boxes(12, 48, 77, 2.0, 20.0, gen)
    source = original * original.new_tensor([sx, sy, sx, sy])
    assert torch.equal(frame.original_to_canvas(original, mode='exact'),
                       grid.to_zoomed([source], mode='exact')[0])
    ratios = frame.zoom_ratios(original)
    assert ratios.keys() == {'mask', 'box'}
    assert torch.equal(ratios['mask'], grid.magnification([source])[0])
    assert torch.equal(ratios['box'], grid.box_magnification([source])[0])
    # a non-uniform zoom: the ratios are not all the uniform 1
    assert (ratios['box'] - 1).abs().max() > 0.05


def test_of_meta_reads_mmdet_metainfo():
    grid = _grid()
    frame = ZoomFrame.of_meta(dict(scale_factor=SCALE, ori_shape=(48, 77, 3)),
                              grid)
    assert frame.scale_factor == SCALE
    assert frame.original_shape == (48, 77)
    bare = ZoomFrame.of_meta({}, grid)
    assert bare.scale_factor == (1.0, 1.0)
    assert bare.original_shape == (40, 56)  # no resize: the source


def test_misuse_is_refused():
    with pytest.raises(ValueError, match='positive'):
        ZoomFrame((0.0, 1.0))
    with pytest.raises(ValueError, match=r'\(sx, sy\)'):
        ZoomFrame((1.0, 1.0, 1.0, 1.0))
    two = ZoomGrid.uniform([(40, 56)] * 2, [(32, 48)] * 2)
    with pytest.raises(ValueError, match='one image'):
        ZoomFrame(SCALE, grid=two)
    with pytest.raises(ValueError, match='x, y'):
        ZoomFrame(SCALE).to_original(torch.zeros(3, 3))
    with pytest.raises(ValueError, match='no grid'):
        ZoomFrame(SCALE).canvas_to_original(torch.zeros(1, 4))
