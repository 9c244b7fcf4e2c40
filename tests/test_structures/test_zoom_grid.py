"""ZoomGrid: warp, boxes both ways, nearest-neighbour exactness."""
import pytest
import torch
import torch.nn.functional as F
from zoom_fields import radial_zoom_offsets, random_boxes, smooth_random_offsets

from zoomdet_mm.structures import (ZoomGrid, aligned_iou, corner_displacement,
                                   sort_corners)


def brute_force_nearest(points: torch.Tensor, queries: torch.Tensor):
    """argmin over every pixel (first minimum = smallest raster index)."""
    pts = points.reshape(-1, 2).double()
    q = queries.double()
    out = []
    for chunk in q.split(256):
        d = (pts[None, :, 0] - chunk[:, None, 0])**2 \
            + (pts[None, :, 1] - chunk[:, None, 1])**2
        out.append(d.argmin(dim=1))
    return torch.cat(out)


# --------------------------------------------------------------------------
# uniform grid: the exact scale map
# --------------------------------------------------------------------------
def test_uniform_warp_equals_interpolate(gen):
    img = torch.rand(1, 3, 37, 53, generator=gen)
    for out_shape in [(20, 29), (37, 53), (61, 90)]:
        grid = ZoomGrid.uniform((37, 53), out_shape, batch_size=1)
        ref = F.interpolate(img, size=out_shape, mode='bilinear',
                            align_corners=False)
        torch.testing.assert_close(grid.warp(img), ref, atol=1e-5, rtol=0)


def test_padded_batch_warp_uses_each_valid_region(gen):
    shapes_src, shapes_out = [(40, 60), (30, 44)], [(20, 30), (16, 22)]
    imgs = torch.full((2, 3, 40, 60), 7.0)  # padding would show as 7
    crops = [torch.rand(1, 3, h, w, generator=gen) for h, w in shapes_src]
    for i, (h, w) in enumerate(shapes_src):
        imgs[i, :, :h, :w] = crops[i][0]
    grid = ZoomGrid.uniform(shapes_src, shapes_out, out_pad_shape=(24, 32))
    out = grid.warp(imgs, padding_value=-1.0)
    assert out.shape == (2, 3, 24, 32)
    for i, (h, w) in enumerate(shapes_out):
        ref = F.interpolate(crops[i], size=(h, w), mode='bilinear',
                            align_corners=False)
        torch.testing.assert_close(out[i:i + 1, :, :h, :w], ref, atol=1e-5,
                                   rtol=0)
        assert (out[i, :, h:, :] == -1).all() and (out[i, :, :, w:] == -1).all()


def bilinear_reference(image: torch.Tensor, points: torch.Tensor):
    """``(C, H, W)`` sampled at ``(..., 2)`` continuous pixel positions,
    clamped to the outermost pixel centres (the edge pixel beyond them)."""
    h, w = image.shape[-2:]
    x = points[..., 0].clamp(0.5, w - 0.5) - 0.5
    y = points[..., 1].clamp(0.5, h - 0.5) - 0.5
    x0 = x.floor().long().clamp(max=w - 2)
    y0 = y.floor().long().clamp(max=h - 2)
    s, t = x - x0, y - y0
    return ((1 - s) * (1 - t) * image[:, y0, x0]
            + s * (1 - t) * image[:, y0, x0 + 1]
            + (1 - s) * t * image[:, y0 + 1, x0]
            + s * t * image[:, y0 + 1, x0 + 1])


@pytest.mark.parametrize('padded', [False, True])
def test_warp_beyond_the_source_takes_the_edge_pixel(gen, padded):
    """Positions past the outermost pixel centres (a zoom pulling in the
    border) sample the edge pixel of each image's own extent, whether the
    image fills its tensor (grid_sample's border mode alone) or not."""
    shapes = [(23, 31), (23, 31)] if not padded else [(23, 31), (17, 20)]
    images = torch.rand(2, 3, 23, 31, generator=gen, dtype=torch.float64)
    grid = torch.empty(2, 9, 11, 2, dtype=torch.float64)
    for i, (h, w) in enumerate(shapes):
        grid[i, ..., 0] = torch.rand(9, 11, generator=gen,
                                     dtype=torch.float64) * (w + 16) - 8
        grid[i, ..., 1] = torch.rand(9, 11, generator=gen,
                                     dtype=torch.float64) * (h + 16) - 8
    out = ZoomGrid(grid, shapes, [(9, 11)] * 2).warp(images)
    for i, (h, w) in enumerate(shapes):
        ref = bilinear_reference(images[i, :, :h, :w], grid[i])
        torch.testing.assert_close(out[i], ref, atol=1e-10, rtol=0)


def test_uniform_boxes_are_the_scale_map_including_edges(gen):
    src, out = (300, 500), (120, 160)
    sx, sy = out[1] / src[1], out[0] / src[0]
    scale = torch.tensor([sx, sy, sx, sy])
    boxes = random_boxes(200, *src, 4, 120, gen)  # >= 1 canvas px
    edges = torch.tensor([[0., 0., 500., 300.], [0., 10., 30., 300.],
                          [470., 0., 500., 25.]])
    boxes = torch.cat([boxes, edges])
    grid = ZoomGrid.uniform(src, out, batch_size=1)

    exact = grid.to_zoomed([boxes], mode='exact')[0]
    torch.testing.assert_close(exact, boxes * scale, atol=2e-4, rtol=0)
    nearest = grid.to_zoomed([boxes], mode='nearest')[0]
    assert ((nearest - boxes * scale).abs() <= 0.5 + 1e-4).all()
    back = grid.to_source([boxes * scale])[0]
    torch.testing.assert_close(back, boxes, atol=5e-4, rtol=0)
    roundtrip = grid.to_source(grid.to_zoomed([boxes], mode='exact'))[0]
    assert aligned_iou(roundtrip, boxes).min() > 1 - 1e-4


def test_identity_grid_keeps_boxes(gen):
    boxes = random_boxes(50, 64, 96, 1, 40, gen)
    grid = ZoomGrid.uniform((64, 96), (64, 96), batch_size=1)
    torch.testing.assert_close(grid.to_zoomed([boxes], 'exact')[0], boxes,
                               atol=1e-4, rtol=0)
    torch.testing.assert_close(grid.to_source([boxes])[0], boxes, atol=1e-4,
                               rtol=0)
    # box corners lie on pixel boundaries: the lattice of canvas pixel
    # corners maps integer boxes exactly, also in nearest mode
    integer = boxes.round()
    integer[:, 2:] = torch.maximum(integer[:, 2:], integer[:, :2] + 1)
    assert torch.equal(grid.to_zoomed([integer], 'nearest')[0], integer)
    half = ZoomGrid.uniform((64, 96), (32, 48), batch_size=1)
    even = integer - integer % 2
    even[:, 2:] = torch.maximum(even[:, 2:], even[:, :2] + 2)
    assert torch.equal(half.to_zoomed([even], 'nearest')[0], even / 2)


# --------------------------------------------------------------------------
# nearest neighbour equals brute force
# --------------------------------------------------------------------------
@pytest.mark.parametrize('field', ['smooth', 'magnifying'])
def test_nearest_equals_brute_force(field, gen):
    src_shapes, out_shapes = [(400, 640), (300, 420)], [(90, 144), (64, 90)]
    if field == 'smooth':
        offsets = smooth_random_offsets(2, (7, 11), 0.08, gen)
    else:
        offsets = radial_zoom_offsets((20, 32), [(-0.5, -0.3), (0.3, 0.4),
                                                 (0.7, -0.6)],
                                      strength=0.7, sigma=0.2, batch=2)
    grid = ZoomGrid.from_offsets(offsets, src_shapes, out_shapes)
    total = 0
    for i, (hs, ws) in enumerate(src_shapes):
        q = torch.rand(6000, 2, generator=gen) * torch.tensor([ws, hs])
        # exact ties too: queries on mapped lattice points and midpoints
        lattice = grid.corners(i)
        pts = lattice.reshape(-1, 2)
        pick = torch.randint(0, pts.shape[0] - 1, (500,), generator=gen)
        q = torch.cat([q, pts[pick], (pts[pick] + pts[pick + 1]) / 2])
        w1 = lattice.shape[1]
        got = grid.nearest_corner(i, q)
        got = got[:, 1] * w1 + got[:, 0]
        want = brute_force_nearest(lattice, q)
        d_got = (pts[got].double() - q.double()).pow(2).sum(1)
        d_want = (pts[want].double() - q.double()).pow(2).sum(1)
        torch.testing.assert_close(d_got, d_want, rtol=0, atol=0)
        assert torch.equal(got, want)
        total += q.shape[0]
    assert total >= 10_000


def test_corner_lattice_is_the_bilinear_map(gen):
    offsets = smooth_random_offsets(1, (4, 6), 0.1, gen)
    grid = ZoomGrid.from_offsets(offsets, (90, 120), (30, 45))
    j, i = torch.meshgrid(torch.arange(46.), torch.arange(31.), indexing='xy')
    lattice = torch.stack([j, i], dim=-1).reshape(-1, 2)
    want = grid.points_to_source(0, lattice).reshape(31, 46, 2)
    torch.testing.assert_close(grid.corners(0), want, atol=1e-4, rtol=0)


def test_nearest_never_returns_padding_pixels(gen):
    offsets = smooth_random_offsets(2, (5, 5), 0.05, gen)
    grid = ZoomGrid.from_offsets(offsets, [(100, 100), (60, 80)],
                                 [(50, 50), (30, 40)], out_pad_shape=(64, 64))
    boxes = random_boxes(300, 60, 80, 1, 50, gen)
    # the search itself, before to_zoomed clips its answer to the canvas
    corner = grid.nearest_corner(1, boxes.reshape(-1, 2))
    assert corner[:, 0].max() <= 40 and corner[:, 1].max() <= 30
    assert corner[:, 0].max() == 40 and corner[:, 1].max() == 30


# --------------------------------------------------------------------------
# round trip under a strong zoom, and the IoU bounds of Sec. 3.5
# --------------------------------------------------------------------------
def strong_zoom_case(gen, n=400):
    src, out = (1024, 1024), (512, 512)
    centres = [(-0.5, -0.5), (0.45, -0.35), (-0.3, 0.5), (0.5, 0.5)]
    offsets = radial_zoom_offsets((64, 64), centres, strength=0.5,
                                  sigma=0.2)
    grid = ZoomGrid.from_offsets(offsets, src, out)
    # small boxes (8-32 px) around the zoom centres
    c = torch.tensor(centres)[torch.randint(0, 4, (n,), generator=gen)]
    c = (c + 1) / 2 * 1024 + (torch.rand(n, 2, generator=gen) - 0.5) * 80
    wh = 8 + torch.rand(n, 2, generator=gen) * 24
    boxes = torch.cat([c - wh / 2, c + wh / 2], dim=1)
    return grid, boxes


def test_roundtrip_iou_under_strong_zoom(gen):
    grid, boxes = strong_zoom_case(gen)
    m = grid.magnification([boxes])[0]
    assert m.min() >= 1.5, 'the case must magnify every box >= 1.5x'
    results = {}
    for mode in ('nearest', 'exact'):
        back = grid.to_source(grid.to_zoomed([boxes], mode=mode))[0]
        results[mode] = aligned_iou(back, boxes)
    assert results['nearest'].mean() >= 0.92
    assert results['exact'].mean() >= 0.98


def sec_3_5_bound(boxes: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """The paper's Sec. 3.5 bound, ``(wh - tau d) / (wh + tau d)``."""
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    reach = tau * (w**2 + h**2).sqrt()
    return (w * h - reach) / (w * h + reach)


def corner_bound(boxes: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """``1 - 2 tau sqrt(1/w^2 + 1/h^2)``: the IoU bound for corners that
    move *independently*, each by at most ``tau``.

    Proof (box ``w x h``, moved box with sorted corners): per axis the
    corner moves split into the parts that shrink the box, ``s_x, s_y``,
    and the parts that grow it, ``g_x, g_y``. Then ``I = (w - s_x)(h -
    s_y) >= wh - S`` with ``S = h s_x + w s_y``, and ``U = wh + (w - s_x)
    g_y + (h - s_y) g_x + g_x g_y <= wh + G + G^2 / 4wh`` with ``G = h g_x
    + w g_y``; Cauchy-Schwarz per corner gives ``S + G <= 2 tau d``. The
    ratio is smallest at ``S = 2 tau d``: ``IoU >= 1 - 2 tau d / wh``
    (the other end, ``G = 2 tau d``, gives ``1 / (1 + u)^2 >= 1 - 2u``).
    It is the paper's own first-order ``IoU_min``, and it is tight to
    first order: both corners moving inward along ``(h, w) / d``.
    """
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    return 1 - 2 * tau * (1 / w**2 + 1 / h**2).sqrt()


def displaced(boxes, d1, d2):
    return torch.cat([boxes[:, :2] + d1, boxes[:, 2:] + d2], dim=1)


def test_sec_3_5_bound_holds_when_both_corners_move_alike(gen):
    """The paper's worst case, a translation of the whole box by ``tau``
    in any direction, never goes below its bound. A failure means the
    IoU or displacement helpers are wrong, not the paper."""
    n = 4000
    boxes = random_boxes(n, 500, 500, 2, 80, gen).double()
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    tau = torch.rand(n, generator=gen, dtype=torch.float64) * \
        torch.minimum(w, h) / 2
    theta = torch.rand(n, generator=gen, dtype=torch.float64) * 2 * torch.pi
    # half of them along the paper's worst direction, into the box
    worst = torch.arange(n) % 2 == 0
    theta[worst] = torch.atan2(w, h)[worst]
    shift = tau[:, None] * torch.stack([theta.cos(), theta.sin()], dim=1)
    moved = displaced(boxes, shift, shift)
    tau_seen = corner_displacement(moved, boxes)
    torch.testing.assert_close(tau_seen, tau)
    iou = aligned_iou(moved, boxes)
    assert (iou >= sec_3_5_bound(boxes, tau) - 1e-12).all()


def test_sec_3_5_bound_fails_when_corners_move_apart():
    """Corners that move independently break the paper's bound: both
    corners of a 10 x 10 box moving 1 px inward along the diagonal give
    IoU 0.737 < 0.752. The nearest-corner transform moves each corner on
    its own, so this happens for real: under a plain 4x reduction the
    box (2.1, 9.9) snaps to canvas corners (1, 2), i.e. (4, 8) back in
    the source, IoU 0.263 below the bound 0.345. The corrected bound holds
    in both cases and is tight to first order."""
    box = torch.tensor([[0., 0., 10., 10.]], dtype=torch.float64)
    step = torch.tensor([[1., 1.]], dtype=torch.float64) / 2**0.5
    inward = displaced(box, step, -step)
    tau = corner_displacement(inward, box)
    iou = aligned_iou(inward, box)
    assert float(iou) == pytest.approx((10 - 2**0.5)**2 / 100)  # 0.7372
    assert float(sec_3_5_bound(box, tau)) == pytest.approx(0.75221, abs=1e-5)
    assert iou < sec_3_5_bound(box, tau)
    # tight: inward along (h, w) / d the IoU is the bound + 4 tau^2 / d^2
    torch.testing.assert_close(iou, corner_bound(box, tau) + 4 * tau**2 / 200)

    grid = ZoomGrid.uniform((64, 64), (16, 16), batch_size=1)
    src = torch.tensor([[2.1, 2.1, 9.9, 9.9]])
    zoomed = grid.to_zoomed([src], mode='nearest')[0]
    assert torch.equal(zoomed, torch.tensor([[1., 1., 2., 2.]]))
    back = grid.to_source([zoomed])[0].double()
    torch.testing.assert_close(back, torch.tensor([[4., 4., 8., 8.]],
                                                  dtype=torch.float64))
    src, tau = src.double(), corner_displacement(back, src.double())
    iou = aligned_iou(back, src)
    assert float(iou) == pytest.approx(16 / 7.8**2)                 # 0.263
    assert float(sec_3_5_bound(src, tau)) == pytest.approx(0.3449, abs=1e-4)
    assert iou < sec_3_5_bound(src, tau)
    assert iou >= corner_bound(src, tau)


def test_corner_bound_holds_for_independent_corner_moves(gen):
    """The corrected bound against adversarial moves: each corner by up
    to ``tau`` in any direction, half of them both inward along the
    worst direction (where the bound is nearly reached)."""
    n = 4000
    boxes = random_boxes(n, 500, 500, 2, 80, gen).double()
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    tau = torch.rand(n, generator=gen, dtype=torch.float64) * \
        torch.minimum(w, h) / 2.5
    moves = []
    for _ in range(2):
        r = tau * torch.rand(n, generator=gen, dtype=torch.float64)
        a = torch.rand(n, generator=gen, dtype=torch.float64) * 2 * torch.pi
        moves.append(r[:, None] * torch.stack([a.cos(), a.sin()], dim=1))
    d = (w**2 + h**2).sqrt()
    worst = (tau / d)[:, None] * torch.stack([h, w], dim=1)
    inward = torch.arange(n) % 2 == 0
    moves[0][inward], moves[1][inward] = worst[inward], -worst[inward]
    moved = displaced(boxes, *moves)
    tau_seen = corner_displacement(moved, boxes)
    iou = aligned_iou(moved, boxes)
    assert (iou >= corner_bound(boxes, tau_seen) - 1e-12).all()
    # the inward half is within 4 tau^2 / d^2 of it (first-order tight)
    gap = (iou - corner_bound(boxes, tau_seen))[inward]
    torch.testing.assert_close(gap, (4 * tau_seen**2 / d**2)[inward])
    # and many of them are below the paper's bound
    assert (iou < sec_3_5_bound(boxes, tau_seen))[inward].float().mean() > 0.9


def test_roundtrip_under_reduction_breaks_only_the_paper_bound(gen):
    """Under a 4x reduction with a smooth random field, corners snap up to
    two source pixels each on their own: some small boxes fall below the
    paper's bound (what tools/analysis/box_roundtrip_iou.py counts as
    'below bound'), none below the corrected one."""
    offsets = smooth_random_offsets(1, (5, 5), 0.05, gen)
    grid = ZoomGrid.from_offsets(offsets, (256, 256), (64, 64))
    boxes = random_boxes(2000, 256, 256, 4, 40, gen)
    back = grid.to_source(grid.to_zoomed([boxes], mode='nearest'))[0]
    boxes, back = boxes.double(), back.double()
    tau = corner_displacement(back, boxes)
    iou = aligned_iou(back, boxes)
    assert (iou < sec_3_5_bound(boxes, tau) - 1e-6).sum() >= 10  # 22
    assert (iou >= corner_bound(boxes, tau) - 1e-6).all()


@pytest.mark.parametrize('mode', ['nearest', 'exact'])
def test_roundtrip_under_strong_zoom_respects_the_corner_bound(mode, gen):
    """Every box of the strong zoom, to the canvas and back: 'exact' comes
    back to float rounding; 'nearest' moves each corner by at most the
    longest diagonal of a corner-lattice cell (a wrong corner moves it
    further), and keeps the IoU the corrected bound promises for that
    displacement (which any pair of boxes satisfies: it only checks the
    bound's own algebra)."""
    grid, boxes = strong_zoom_case(gen)
    back = grid.to_source(grid.to_zoomed([boxes], mode=mode))[0]
    boxes = sort_corners(boxes).double()
    back = back.double()
    tau = corner_displacement(back, boxes)
    if mode == 'exact':
        assert tau.max() < 1e-2
        return
    corners = grid.corners(0).double()
    diagonal = torch.maximum(
        (corners[1:, 1:] - corners[:-1, :-1]).norm(dim=-1),
        (corners[1:, :-1] - corners[:-1, 1:]).norm(dim=-1))
    assert 0.5 < tau.max() <= float(diagonal.max())
    assert (aligned_iou(back, boxes) >= corner_bound(boxes, tau) - 1e-6).all()


# --------------------------------------------------------------------------
# every box survives; clear errors
# --------------------------------------------------------------------------
def test_every_box_survives_degenerate_and_outside():
    boxes = torch.tensor([[5., 5., 5., 5.],        # zero size
                          [30., 20., 10., 10.],    # swapped corners
                          [-50., -50., -10., -10.],  # outside
                          [0., 0., 1e6, 1e6]])     # beyond the image
    grid = ZoomGrid.uniform((60, 80), (30, 40), batch_size=1)
    for mode in ('nearest', 'exact'):
        z = grid.to_zoomed([boxes], mode=mode, min_size=1.0)[0]
        assert z.shape == (4, 4)
        assert ((z[:, 2:] - z[:, :2]) >= 1.0 - 1e-6).all()
        assert (z[:, [0, 2]] >= 0).all() and (z[:, [0, 2]] <= 40).all()
        assert (z[:, [1, 3]] >= 0).all() and (z[:, [1, 3]] <= 30).all()
    s = grid.to_source([boxes], min_size=2.0)[0]
    assert s.shape == (4, 4) and ((s[:, 2:] - s[:, :2]) >= 2.0 - 1e-6).all()
    empty = grid.to_zoomed([torch.zeros(0, 4)])[0]
    assert empty.shape == (0, 4)


def test_non_finite_offsets_raise():
    offsets = torch.zeros(1, 2, 4, 4)
    offsets[0, 0, 1, 1] = float('nan')
    with pytest.raises(ValueError, match='NaN or Inf'):
        ZoomGrid.from_offsets(offsets, (40, 40), (20, 20))


def test_bad_arguments_raise():
    grid = ZoomGrid.uniform((40, 40), (20, 20), batch_size=1)
    with pytest.raises(ValueError, match="'nearest' or 'exact'"):
        grid.to_zoomed([torch.zeros(1, 4)], mode='bicubic')
    with pytest.raises(ValueError, match='batch of 1'):
        grid.to_source([torch.zeros(1, 4), torch.zeros(1, 4)])
    with pytest.raises(ValueError, match='at least 2x2'):
        ZoomGrid.uniform((40, 40), (1, 20), batch_size=1)


def test_grid_stays_float32_under_autocast():
    offsets = torch.zeros(1, 2, 4, 4, dtype=torch.bfloat16)
    with torch.autocast('cpu', dtype=torch.bfloat16):
        grid = ZoomGrid.from_offsets(offsets, (40, 40), (20, 20))
        out = grid.warp(torch.rand(1, 3, 40, 40).bfloat16())
    assert grid.grid.dtype == torch.float32 and out.dtype == torch.float32


# ----------------------------------------------------------------------
# the separable, fold-free grid
# ----------------------------------------------------------------------
def test_equal_axis_densities_are_the_uniform_resize():
    from zoomdet_mm.structures import ZoomGrid
    shapes = dict(src_shape=[(90, 120), (60, 100)],
                  out_shape=[(30, 40), (24, 32)], out_pad_shape=(32, 48))
    grid = ZoomGrid.from_axis_densities(
        torch.full((2, 6), 3.0, dtype=torch.float64),
        torch.full((2, 4), 0.5, dtype=torch.float64), **shapes)
    want = ZoomGrid.uniform(**shapes)
    for i in range(2):
        torch.testing.assert_close(grid.points(i), want.points(i).double())


def test_axis_densities_are_fold_free_separable_and_magnify_the_peak():
    from zoomdet_mm.structures import ZoomGrid
    gen = torch.Generator().manual_seed(0)
    dx = torch.rand(1, 16, generator=gen, dtype=torch.float64) * 3 + 0.2
    dy = torch.rand(1, 12, generator=gen, dtype=torch.float64) * 3 + 0.2
    dx[0, 5] = 40.0  # a peak
    grid = ZoomGrid.from_axis_densities(dx, dy, (240, 320), (96, 128))
    g = grid.points(0)
    assert (g[:, 1:, 0] > g[:, :-1, 0]).all()  # strictly increasing
    assert (g[1:, :, 1] > g[:-1, :, 1]).all()
    assert torch.equal(g[..., 0], g[:1, :, 0].expand_as(g[..., 0]))
    assert torch.equal(g[..., 1], g[:, :1, 1].expand_as(g[..., 1]))
    # the valid canvas spans the valid source: first and last spans
    # end at the source borders
    span = g[0, 1:, 0] - g[0, :-1, 0]
    assert float(g[0, 0, 0] - span[0] / 2) == pytest.approx(0.0, abs=0.6)
    assert float(g[0, -1, 0] + span[-1] / 2) == pytest.approx(320, abs=0.6)
    # cell 5 covers canvas columns 40-47: magnified, far above uniform
    mag = grid.pixel_magnification(0)
    assert mag[:, 42:46].min() > 2.0
    # a box keeps its shape: there and back is exact up to the lattice
    box = torch.tensor([[101.0, 37.0, 131.0, 61.0]], dtype=torch.float64)
    back = grid.to_source(grid.to_zoomed([box], mode='exact'))[0]
    torch.testing.assert_close(back, box, atol=1e-6, rtol=0)


def test_axis_densities_gradcheck_and_bad_input():
    from zoomdet_mm.structures import ZoomGrid
    box = [torch.tensor([[20.0, 10.0, 44.0, 30.0]], dtype=torch.float64)]

    def ratio(dx, dy):
        grid = ZoomGrid.from_axis_densities(dx, dy, (48, 64), (12, 16))
        return grid.magnification(box)[0]

    gen = torch.Generator().manual_seed(1)
    dx = (torch.rand(1, 5, generator=gen, dtype=torch.float64) + 0.5
          ).requires_grad_()
    dy = (torch.rand(1, 4, generator=gen, dtype=torch.float64) + 0.5
          ).requires_grad_()
    assert torch.autograd.gradcheck(ratio, (dx, dy))
    with pytest.raises(ValueError, match='positive'):
        ZoomGrid.from_axis_densities(torch.zeros(1, 4), torch.ones(1, 4),
                                     (48, 64), (12, 16))


@pytest.mark.parametrize('channels,rows', [(3, 10), (4, 10), (3, 7)])
@pytest.mark.parametrize('threads', [2, 3])
def test_split_grid_sample_is_grid_sample(gen, channels, rows, threads):
    """One image's sampling split across threads (channel groups, or row
    chunks sampling the same input) gives grid_sample's values and
    gradients."""
    from zoomdet_mm.structures.resampling import threaded_grid_sample
    image = torch.rand(1, channels, 13, 17, generator=gen,
                       dtype=torch.float64, requires_grad=True)
    where = (torch.rand(1, rows, 9, 2, generator=gen, dtype=torch.float64)
             * 2.4 - 1.2).requires_grad_()
    kwargs = dict(mode='bilinear', padding_mode='border',
                  align_corners=False)
    weights = torch.rand(1, channels, rows, 9, generator=gen,
                         dtype=torch.float64)
    saved = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        outs = [fn(image, where, **kwargs)
                for fn in (F.grid_sample, threaded_grid_sample)]
        grads = [torch.autograd.grad((out * weights).sum(), (image, where))
                 for out in outs]
    finally:
        torch.set_num_threads(saved)
    assert outs[1].shape == outs[0].shape
    torch.testing.assert_close(outs[1], outs[0], atol=1e-12, rtol=0)
    for got, want in zip(grads[1], grads[0]):
        torch.testing.assert_close(got, want, atol=1e-12, rtol=1e-12)
