"""ZoomGrid's pixel maps both ways (``warp`` / ``unwarp``) and the paper's
box-area zoom ratio (``box_magnification``)."""
import pytest
import torch
import torch.nn.functional as F

from zoomdet_mm.structures import ZoomGrid


def linear_zoom(size: int = 100, lo: float = 25.0, hi: float = 75.0):
    """A canvas the size of the source showing only ``[lo, hi]^2`` of it:
    ``u(x) = lo + (hi - lo) / size * x`` exactly (offsets given at every
    canvas pixel, so their upsampling is the identity)."""
    centres = torch.arange(size, dtype=torch.float64) + 0.5
    target = lo + (hi - lo) / size * centres
    du = (target - centres) / (size / 2)
    offsets = torch.stack([du[None, :].expand(size, -1),
                           du[:, None].expand(-1, size)])[None]
    return ZoomGrid.from_offsets(offsets, (size, size), (size, size))


def smooth_field(h: int = 48, w: int = 64, strength: float = 0.25):
    ys = (torch.arange(12) + 0.5) / 12 * 2 - 1
    xs = (torch.arange(16) + 0.5) / 16 * 2 - 1
    py, px = torch.meshgrid(ys, xs, indexing='ij')
    weight = strength * torch.exp(-(px**2 + py**2) / 0.3)
    offsets = torch.stack([-px * weight, -py * weight])[None].double()
    return ZoomGrid.from_offsets(offsets, (h, w), (h, w))


def smooth_image(h: int = 48, w: int = 64) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64),
                            torch.arange(w, dtype=torch.float64),
                            indexing='ij')
    return (torch.sin(xs / 7) + torch.cos(ys / 5))[None, None]


def test_nearest_warp_takes_the_source_pixel_under_each_centre():
    labels = torch.randint(0, 9, (1, 1, 30, 42)).float()
    # 3x: canvas centres fall on source pixel centres
    grid = ZoomGrid.uniform((30, 42), (10, 14), batch_size=1)
    out = grid.warp(labels, mode='nearest')
    assert torch.equal(out, labels[:, :, 1::3, 1::3])
    bilinear = grid.warp(labels)
    # every sample on a pixel centre: bilinear reads the same pixel
    torch.testing.assert_close(bilinear, out, atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match='nearest'):
        grid.warp(labels, mode='bicubic')


def test_nearest_warp_never_blends_labels_under_a_field():
    grid = smooth_field()
    labels = torch.randint(0, 5, (1, 1, 48, 64)).float()
    out = grid.warp(labels, mode='nearest')
    u = grid.grid[0, ..., 0].floor().long().clamp(0, 63)
    v = grid.grid[0, ..., 1].floor().long().clamp(0, 47)
    assert torch.equal(out[0, 0], labels[0, 0][v, u])


def test_unwarp_of_the_identity_is_the_identity():
    grid = ZoomGrid.uniform((20, 30), (20, 30), batch_size=1)
    image = torch.rand(2, 3, 20, 30)
    back = grid.unwarp(0, image)
    torch.testing.assert_close(back, image, atol=1e-5, rtol=0)
    labels = torch.randint(0, 7, (1, 1, 20, 30)).float()
    assert torch.equal(grid.unwarp(0, labels, mode='nearest'), labels)


def test_unwarp_to_a_size_is_a_bilinear_resize_of_a_uniform_canvas():
    grid = ZoomGrid.uniform((20, 30), (20, 30), batch_size=1)
    image = torch.rand(1, 2, 20, 30)
    back = grid.unwarp(0, image, size=(40, 60))
    want = F.interpolate(image, size=(40, 60), mode='bilinear',
                         align_corners=False)
    torch.testing.assert_close(back, want, atol=1e-5, rtol=0)


def test_unwarp_inverts_warp_under_a_non_uniform_field():
    """Round trip of a smooth image through a fold-free field: the error of
    ``unwarp`` is far below the error of ignoring the field (a plain
    resize back), so it really inverts the grid."""
    grid = smooth_field()
    image = smooth_image()
    canvas = grid.warp(image)
    back = grid.unwarp(0, canvas, step=1)
    inner = (slice(None), slice(None), slice(6, -6), slice(6, -6))
    err = (back - image)[inner].abs().max()
    naive = (canvas - image)[inner].abs().max()
    assert naive > 0.1
    # what is left is the two bilinear resamplings' own error
    assert err < 0.08 * naive
    coarse = grid.unwarp(0, canvas, step=4)
    assert (coarse - image)[inner].abs().max() < 0.1 * naive


def test_unwarp_checks_the_canvas_shape():
    grid = ZoomGrid.uniform((20, 30), (10, 15), batch_size=1)
    with pytest.raises(ValueError, match='10, 15'):
        grid.unwarp(0, torch.zeros(1, 1, 20, 30))


def test_box_magnification_is_the_area_ratio_of_the_transformed_box():
    grid = linear_zoom()  # 2x along each axis over the centre
    boxes = torch.tensor([[30., 30., 60., 60.], [40., 50., 44., 58.]],
                         dtype=torch.float64)
    ratios = grid.box_magnification([boxes])[0]
    torch.testing.assert_close(ratios, torch.full((2, ), 4.0,
                                                  dtype=torch.float64))
    uniform = ZoomGrid.uniform((100, 100), (50, 50), batch_size=1)
    torch.testing.assert_close(uniform.box_magnification([boxes])[0],
                               torch.ones(2))


def test_box_and_mask_ratios_differ_where_the_canvas_shows_part_of_a_box():
    """A box half outside what the canvas shows: the box ratio reads its
    corners (the outer one clamped to the canvas edge), the mask ratio
    counts only the pixels that sample it."""
    grid = linear_zoom()
    box = torch.tensor([[0., 40., 50., 60.]], dtype=torch.float64)
    shown = torch.tensor([[25., 40., 50., 60.]], dtype=torch.float64)
    mask = grid.magnification([box])[0]
    torch.testing.assert_close(mask * 50 * 20, 4.0 * 25 * 20
                               * torch.ones(1, dtype=torch.float64),
                               rtol=0.02, atol=0)
    assert grid.box_magnification([shown])[0].item() == pytest.approx(4.0)
