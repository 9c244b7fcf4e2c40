"""The saliency core: Recasens' attraction, FOVEA's box KDE, and
``ZoomGrid.from_lattice``."""
import math

import pytest
import torch

from zoomdet_mm.structures import ZoomGrid, attraction, box_kde


def lattice(m: int, n: int, dtype=torch.float32) -> torch.Tensor:
    """``(m, n, 2)`` node fractions ``(c / (n - 1), r / (m - 1))``."""
    ys = torch.linspace(0, 1, m, dtype=dtype)
    xs = torch.linspace(0, 1, n, dtype=dtype)
    return torch.stack(torch.meshgrid(xs, ys, indexing='xy'), dim=-1)


def peaked(m: int, n: int, row: float, col: float, sigma: float = 1.5,
           height: float = 30.0) -> torch.Tensor:
    """``(1, m, n)`` a uniform floor 1 plus a Gaussian bump at a node."""
    r = torch.arange(m, dtype=torch.float32)[:, None]
    c = torch.arange(n, dtype=torch.float32)[None, :]
    bump = torch.exp(-((r - row)**2 + (c - col)**2) / (2 * sigma**2))
    return (1 + height * bump)[None]


@pytest.mark.parametrize('padding', ['replicate', 'reflect'])
@pytest.mark.parametrize('separable', [False, True])
@pytest.mark.parametrize('shape, fwhm', [((31, 51), 13.0), ((31, 51), 4.0),
                                         ((5, 7), 2.0), ((5, 7), 13.0)])
def test_constant_saliency_gives_the_lattice(separable, shape, fwhm,
                                             padding):
    """Exactly in double; to float32 rounding in float (the attraction
    runs in double either way). ``(5, 7)`` at fwhm 13: a kernel wider than
    the lattice, reflected more than once."""
    m, n = shape
    for dtype, atol in ((torch.float64, 1e-12), (torch.float32, 1e-6)):
        for value in (1.0, 1 / (m * n)):  # the scale does not matter
            got = attraction(torch.full((2, m, n), value, dtype=dtype), fwhm,
                             separable, padding)
            assert got.shape == (2, m, n, 2) and got.dtype == dtype
            want = lattice(m, n, dtype)[None].expand_as(got)
            torch.testing.assert_close(got, want, atol=atol, rtol=0)


def test_the_lattice_is_the_uniform_grid():
    """Mixed valid sizes in a padded canvas, source != canvas."""
    src = [(300, 400), (120, 90)]
    out = [(96, 128), (50, 40)]
    pad = (100, 130)
    grid = ZoomGrid.from_lattice(lattice(31, 51)[None].expand(2, -1, -1, -1),
                                 src, out, pad)
    uniform = ZoomGrid.uniform(src, out, pad)
    assert grid.out_pad_shape == pad
    for i in range(2):
        torch.testing.assert_close(grid.points(i), uniform.points(i),
                                   atol=1e-2, rtol=0)
    # boxes go through unchanged, up to the uniform scale
    boxes = [torch.tensor([[40., 30., 80., 90.]]),
             torch.tensor([[0., 0., 90., 120.]])]
    for mag in (grid.box_magnification(boxes), grid.magnification(boxes)):
        for m in mag:
            torch.testing.assert_close(m, torch.ones_like(m), atol=1e-3,
                                       rtol=0)


@pytest.mark.parametrize('separable', [False, True])
def test_a_peak_attracts_the_nodes_and_magnifies_its_box(separable):
    m, n, row, col = 31, 51, 10.0, 35.0
    base = lattice(m, n, torch.float64)
    got = attraction(peaked(m, n, row, col).double(), 13.0, separable)[0]
    peak = torch.tensor([col / (n - 1), row / (m - 1)], dtype=torch.float64)
    before, after = (base - peak).abs(), (got - peak).abs()
    # every node moves toward the peak along each axis, none overshoots
    assert (after <= before + 1e-12).all()
    assert ((got - base) * (peak - base) >= -1e-12).all()
    assert (before - after).max() > 0.04  # two cells of x, one of y
    # the grid magnifies a box at the peak and shrinks one beside the
    # magnified region (the 2-D attraction: on the peak's row; the
    # separable one magnifies that whole row: off its row and column)
    src, out = (300, 510), (310, 510)
    grid = ZoomGrid.from_lattice(got.float()[None], [src], [out])
    cx, cy = float(peak[0]) * src[1], float(peak[1]) * src[0]
    dx, dy = (-100, 100) if separable else (-120, 0)
    boxes = [torch.tensor([[cx - 8, cy - 8, cx + 8, cy + 8],
                           [cx + dx - 8, cy + dy - 8, cx + dx + 8,
                            cy + dy + 8]])]
    ratio = grid.box_magnification(boxes)[0]
    mask = grid.magnification(boxes)[0]
    assert ratio[0] > 2 and mask[0] > 2, (ratio, mask)
    assert ratio[1] < 0.9 and mask[1] < 0.9, (ratio, mask)


@pytest.mark.parametrize('separable', [False, True])
def test_reflect_padding_keeps_a_peak_near_the_edge_from_cropping(separable):
    """Replicated, a peak three nodes from the left edge pulls the edge nodes
    inward (the canvas loses the image's border strip); reflected, the edge
    nodes stay on the edges and the peak still attracts its neighbours."""
    s = peaked(31, 51, row=15, col=3, sigma=0.5, height=100.0)
    cropped = attraction(s, 13.0, separable, 'replicate')
    kept = attraction(s, 13.0, separable, 'reflect')
    assert float(cropped[0, 15, 0, 0]) > 0.01  # 1.5-2.5 % of the width
    torch.testing.assert_close(kept[0, :, 0, 0], torch.zeros(31), atol=1e-9,
                               rtol=0)
    torch.testing.assert_close(kept[0, :, -1, 0], torch.ones(31), atol=1e-9,
                               rtol=0)
    # nodes right of the peak still move toward it
    assert bool((kept[0, 15, 4:9, 0] < lattice(31, 51)[15, 4:9, 0]).all())


def test_separable_attraction_keeps_rows_and_columns_straight():
    gen = torch.Generator().manual_seed(0)
    saliency = torch.rand(2, 9, 13, generator=gen) ** 4 + 0.01
    got = attraction(saliency, 3.0, separable=True)
    x, y = got[..., 0], got[..., 1]
    assert torch.equal(x, x[:, :1].expand_as(x))   # x: the column only
    assert torch.equal(y, y[:, :, :1].expand_as(y))  # y: the row only
    assert (x[:, :, 1:] >= x[:, :, :-1]).all()
    assert (y[:, 1:] >= y[:, :-1]).all()
    # the 2-D attraction of the same map bends them
    bent = attraction(saliency, 3.0, separable=False)[..., 0]
    assert (bent - bent[:, :1]).abs().max() > 1e-3


@pytest.mark.parametrize('separable', [False, True])
def test_gradcheck_attraction(separable):
    gen = torch.Generator().manual_seed(1)
    saliency = (torch.rand(2, 5, 6, generator=gen, dtype=torch.float64)
                + 0.5).requires_grad_()
    assert torch.autograd.gradcheck(
        lambda s: attraction(s, 2.0, separable), (saliency, ))


def brute_force_kde(boxes, src_shapes, lattice_shape, bandwidth, amplitude):
    m, n = lattice_shape
    out = torch.ones(len(boxes), m, n, dtype=torch.float64)
    for i, (b, (h, w)) in enumerate(zip(boxes, src_shapes)):
        for x0, y0, x1, y1 in b.tolist():
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            vx = bandwidth * max(x1 - x0, 1.0)
            vy = bandwidth * max(y1 - y0, 1.0)
            for r in range(m):
                for c in range(n):
                    x, y = c / (n - 1) * w, r / (m - 1) * h
                    out[i, r, c] += amplitude * math.exp(
                        -0.5 * ((x - cx)**2 / vx + (y - cy)**2 / vy))
    return out


def test_box_kde_equals_a_loop_over_boxes_and_nodes():
    boxes = [torch.tensor([[10., 20., 30., 28.], [100., 5., 140., 60.],
                           [0., 0., 0.5, 0.5]]),  # held at one pixel
             torch.tensor([[50., 40., 62., 52.]])]
    src = [(90, 160), (120, 80)]
    got = box_kde(boxes, src, (7, 9), torch.tensor(16.0, dtype=torch.float64),
                  torch.tensor(2.5, dtype=torch.float64))
    want = brute_force_kde(boxes, src, (7, 9), 16.0, 2.5)
    torch.testing.assert_close(got, want)


def test_box_kde_without_boxes_is_the_floor():
    got = box_kde([torch.zeros(0, 4), torch.tensor([[1., 1., 9., 9.]])],
                  [(40, 60), (40, 60)], (4, 5), torch.tensor(8.0),
                  torch.tensor(3.0))
    assert torch.equal(got[0], torch.ones(4, 5))
    assert got[1].max() > 1


def test_gradcheck_box_kde_in_bandwidth_and_amplitude():
    boxes = [torch.tensor([[10., 20., 30., 28.], [40., 5., 55., 40.]]),
             torch.tensor([[5., 5., 12., 30.]])]
    bandwidth = torch.tensor(12.0, dtype=torch.float64, requires_grad=True)
    amplitude = torch.tensor(0.7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda b, a: box_kde(boxes, [(50, 60), (40, 30)], (5, 6), b, a),
        (bandwidth, amplitude))


def test_attraction_refuses_a_non_positive_saliency():
    with pytest.raises(ValueError, match='positive'):
        attraction(torch.zeros(1, 3, 3), 2.0)
    with pytest.raises(ValueError, match='m, n >= 2'):
        attraction(torch.ones(1, 1, 3), 2.0)
