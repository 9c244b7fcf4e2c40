"""Box transforms against answers derived by hand, not by the grid.

Round trips cannot see an error that both directions share, so each grid
here has a transform known independently of ``ZoomGrid``'s own code:

- an affine map (diagonal, and sheared), whose bilinear interpolation,
  corner lattice and linear extension are the map itself: ``to_source`` is
  ``A p + t`` and the exact ``to_zoomed`` is ``A^-1 (q - t)``; the nearest
  corner of a diagonal map is the rounding of that, axis by axis;
- a constant offset field (a shift of a uniform resize);
- a separable, piecewise-constant density, whose pixel centres and hence
  piecewise-linear map are written out below;
- a radial, non-separable zoom, against a brute-force nearest corner over
  the whole corner lattice and a brute-force preimage on a fine lattice,
  both from a bilinear map implemented here (border cells extended by
  padding the centres, not by the grid's own code).
"""
import numpy as np
import pytest
import torch
from zoom_fields import radial_zoom_offsets

from zoomdet_mm.structures import ZoomGrid, sort_corners


def affine_grid(matrix, shift, out_shape, separable: bool = False):
    """The grid of ``T(p) = matrix @ p + shift`` at the canvas pixel centres
    (canvas ``(h, w)``); ``separable``: with its axes given (the separable
    search and inversion)."""
    h, w = out_shape
    a = torch.tensor(matrix, dtype=torch.float64)
    t = torch.tensor(shift, dtype=torch.float64)
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64) + 0.5,
                            torch.arange(w, dtype=torch.float64) + 0.5,
                            indexing='ij')
    p = torch.stack([xs, ys], dim=-1)
    grid = (p @ a.T + t).float()[None]
    axes = None
    if separable:
        axes = (grid[:, 0, :, 0].clone(), grid[:, :, 0, 1].clone())
    return grid, axes


def affine(matrix, shift, points: torch.Tensor) -> torch.Tensor:
    a = torch.tensor(matrix, dtype=torch.float64)
    return points.double() @ a.T + torch.tensor(shift, dtype=torch.float64)


def affine_inverse(matrix, shift, points: torch.Tensor) -> torch.Tensor:
    a = torch.tensor(matrix, dtype=torch.float64)
    return (points.double() - torch.tensor(shift, dtype=torch.float64)) @ \
        torch.linalg.inv(a).T


def corners_of(boxes: torch.Tensor) -> torch.Tensor:
    return boxes.reshape(-1, 2)


# A zoom of x1.6 (x) / x1.25 (y) over a 40 x 60 canvas of a 100 x 120
# source (the uniform resize would be 2 source px per canvas px in x and
# 2.5 in y), showing the source's [15, 90] x [20, 95].
DIAGONAL = ([[1.25, 0.0], [0.0, 1.875]], [15.0, 20.0])
SHEARED = ([[1.25, 0.2], [-0.1, 1.875]], [10.0, 22.0])
SRC, OUT = (100, 120), (40, 60)


@pytest.mark.parametrize('separable', [False, True])
def test_diagonal_affine_zoom_is_its_closed_form(separable):
    matrix, shift = DIAGONAL
    grid, axes = affine_grid(matrix, shift, OUT, separable)
    zoom = ZoomGrid(grid, SRC, OUT, axes=axes)
    # canvas boxes (predictions) -> source: T itself, inside the source
    canvas = torch.tensor([[0., 0., 60., 40.], [3.3, 7.1, 10.9, 12.4],
                           [41.25, 30.5, 59.0, 39.75]])
    want = affine(matrix, shift, corners_of(canvas)).reshape(-1, 4)
    torch.testing.assert_close(zoom.to_source([canvas])[0].double(), want,
                               atol=2e-5, rtol=0)
    # source boxes (GT) -> canvas, exact: T^-1
    source = torch.tensor([[16.2, 21.7, 30.4, 33.3], [40.0, 50.0, 41.5, 52.],
                           [70.1, 60.6, 89.0, 93.0]])
    exact = affine_inverse(matrix, shift, corners_of(source)).reshape(-1, 4)
    torch.testing.assert_close(
        zoom.to_zoomed([source], mode='exact')[0].double(), exact,
        atol=2e-5, rtol=0)
    # nearest: the corner (j, i) nearest in the source; a diagonal map
    # makes that the rounding of T^-1 on each axis (no query on a tie)
    assert ((exact - exact.floor() - 0.5).abs() > 0.05).all()
    nearest = zoom.to_zoomed([source], mode='nearest')[0]
    torch.testing.assert_close(nearest.double(), exact.round(), atol=0,
                               rtol=0)
    # the magnification of the box ratio is the determinant's
    ratio = zoom.box_magnification([source])[0]
    uniform_area = (120 / 60) * (100 / 40)
    torch.testing.assert_close(
        ratio.double(), torch.full((3,), uniform_area / (1.25 * 1.875),
                                   dtype=torch.float64), atol=1e-5, rtol=0)


def test_sheared_affine_zoom_is_its_closed_form():
    """A non-separable affine map takes the generic paths (lattice search,
    Newton on the bilinear cells): still exactly ``T`` and ``T^-1``."""
    matrix, shift = SHEARED
    grid, _ = affine_grid(matrix, shift, OUT)
    zoom = ZoomGrid(grid, SRC, OUT)
    canvas = torch.tensor([[1.0, 2.0, 20.5, 14.25], [30.0, 5.5, 58.0, 39.]])
    want = affine(matrix, shift, corners_of(canvas)).reshape(-1, 4)
    torch.testing.assert_close(zoom.to_source([canvas])[0].double(), want,
                               atol=2e-5, rtol=0)
    # source points whose preimages lie well inside the canvas
    preimages = torch.tensor([[2.5, 3.5], [12.25, 9.75], [31.0, 20.5],
                              [55.5, 36.0], [7.7, 2.2], [44.1, 38.8]],
                             dtype=torch.float64)
    source = affine(matrix, shift, preimages).float().reshape(-1, 4)
    got = zoom.to_zoomed([source], mode='exact')[0].double()
    torch.testing.assert_close(got, preimages.reshape(-1, 4), atol=5e-5,
                               rtol=0)


def test_constant_offsets_shift_the_uniform_resize():
    """``du = 0.3, dv = -0.2`` in the offsets' unit (half the valid source
    side) moves every sample by ``(0.15 w_src, -0.1 h_src)`` source px:
    ``T(p) = k p + (18, -10)`` on a 100 x 120 source and a 50 x 40 canvas
    (k = (3, 2))."""
    src, out = (100, 120), (50, 40)
    offsets = torch.tensor([0.3, -0.2])[None, :, None, None].expand(
        1, 2, 5, 4)
    zoom = ZoomGrid.from_offsets(offsets, src, out)
    matrix, shift = [[3.0, 0.0], [0.0, 2.0]], [18.0, -10.0]
    canvas = torch.tensor([[2.0, 6.0, 10.5, 20.25], [20.0, 30.0, 30.0, 50.]])
    want = affine(matrix, shift, corners_of(canvas)).reshape(-1, 4)
    torch.testing.assert_close(zoom.to_source([canvas])[0].double(), want,
                               atol=1e-4, rtol=0)
    source = torch.tensor([[25.0, 10.0, 40.0, 31.6], [61.0, 45.5, 95.5, 80.]])
    exact = affine_inverse(matrix, shift, corners_of(source)).reshape(-1, 4)
    torch.testing.assert_close(
        zoom.to_zoomed([source], mode='exact')[0].double(), exact,
        atol=1e-4, rtol=0)
    torch.testing.assert_close(
        zoom.to_zoomed([source], mode='nearest')[0].double(), exact.round(),
        atol=0, rtol=0)
    # what the canvas cannot show is clipped to it, not dropped: source
    # x < 18 lies left of the canvas, y > 90 below it
    edge = torch.tensor([[2.0, 80.0, 30.0, 99.0]])
    torch.testing.assert_close(
        zoom.to_zoomed([edge], mode='exact')[0].double(),
        torch.tensor([[0.0, 45.0, 4.0, 50.0]], dtype=torch.float64),
        atol=1e-4, rtol=0)


# The separable density: canvas columns 0-19 and 40-59 at density 1,
# columns 20-39 at density 2, on a 100 px wide source. A canvas pixel
# spans source length proportional to 1 / density: 2 px, or 1 px in the
# middle third, so the pixel centres are u_j = 2 (j + 0.5) (j < 20),
# 40 + (j - 20) + 0.5 (20 <= j < 40), 60 + 2 (j - 40) + 1 (j >= 40). The
# map is linear between centres and extended past the outer ones.
KNOTS_X = [0.0, 19.5, 20.5, 39.5, 40.5, 60.0]
KNOTS_U = [0.0, 39.0, 40.5, 59.5, 61.0, 100.0]


def density_map(x):
    return np.interp(x, KNOTS_X, KNOTS_U)


def density_inverse(u):
    return np.interp(u, KNOTS_U, KNOTS_X)


def density_grid(separable_search: bool = True) -> ZoomGrid:
    density_x = torch.ones(1, 60)
    density_x[:, 20:40] = 2.0
    zoom = ZoomGrid.from_axis_densities(density_x, torch.ones(1, 7),
                                        (70, 100), (35, 60))
    if not separable_search:  # the same grid, searched as any grid
        zoom = ZoomGrid(zoom.grid, zoom.src_shapes, zoom.out_shapes)
    return zoom


@pytest.mark.parametrize('separable_search', [True, False])
def test_separable_density_is_its_piecewise_linear_map(separable_search):
    zoom = density_grid(separable_search)
    centres = zoom.grid[0, 0, :, 0].double().numpy()
    np.testing.assert_allclose(centres, density_map(np.arange(60) + 0.5),
                               atol=1e-4)
    xs = np.array([0.0, 5.25, 19.9, 20.0, 20.3, 33.0, 39.75, 40.2, 59.0,
                   60.0])
    ys = np.linspace(0.0, 35.0, len(xs))
    canvas = torch.tensor(np.stack([xs, ys], 1).reshape(-1, 4)).float()
    got = zoom.to_source([canvas])[0].double().numpy()
    want = np.stack([density_map(xs), ys * 2.0], 1).reshape(-1, 4)
    np.testing.assert_allclose(got, want, atol=1e-4)
    us = np.array([1.0, 38.0, 39.4, 40.0, 41.0, 58.3, 60.2, 61.7, 80.0,
                   99.0])
    vs = np.linspace(0.5, 69.5, len(us))
    source = torch.tensor(np.stack([us, vs], 1).reshape(-1, 4)).float()
    # min_size 0: boxes narrower than a canvas pixel are not held
    exact = zoom.to_zoomed([source], mode='exact',
                           min_size=0.0)[0].double().numpy()
    want = np.stack([density_inverse(us), vs / 2.0], 1).reshape(-1, 4)
    np.testing.assert_allclose(exact, want, atol=1e-4)
    # nearest: the canvas corner whose mapped position is nearest, per
    # axis (the corners of a separable map are separable)
    corners = density_map(np.arange(61.0))
    nearest_x = np.abs(corners[None, :] - us[:, None]).argmin(1)
    nearest_y = np.round(vs / 2.0)
    got = zoom.to_zoomed([source], mode='nearest',
                         min_size=0.0)[0].double().numpy()
    np.testing.assert_array_equal(
        got, np.stack([nearest_x, nearest_y], 1).reshape(-1, 4))


# --------------------------------------------------------------------------
# a radial, non-separable zoom against brute force
# --------------------------------------------------------------------------
def extended_centres(grid: ZoomGrid) -> torch.Tensor:
    """``(h + 2, w + 2, 2)``: the pixel centres padded by one linearly
    extrapolated ring, node ``(k, l)`` at canvas point ``(l - 0.5, k -
    0.5)``."""
    g = grid.points(0).detach().double()
    g = torch.cat([2 * g[:1] - g[1:2], g, 2 * g[-1:] - g[-2:-1]], dim=0)
    return torch.cat([2 * g[:, :1] - g[:, 1:2], g,
                      2 * g[:, -1:] - g[:, -2:-1]], dim=1)


def bilinear_map(nodes: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """The piecewise-bilinear map through ``extended_centres`` at canvas
    points ``(P, 2)`` inside the canvas."""
    fx, fy = points[:, 0] + 0.5, points[:, 1] + 0.5
    x0 = fx.floor().clamp(0, nodes.shape[1] - 2).long()
    y0 = fy.floor().clamp(0, nodes.shape[0] - 2).long()
    s, t = (fx - x0)[:, None], (fy - y0)[:, None]
    return ((1 - s) * (1 - t) * nodes[y0, x0] + s * (1 - t) * nodes[y0, x0 + 1]
            + (1 - s) * t * nodes[y0 + 1, x0] + s * t * nodes[y0 + 1, x0 + 1])


def radial_case(margin: float = 10.0):
    """The zoom, and 150 boxes' corners at least ``margin`` source px
    inside the 320 x 240 source."""
    src, out = (240, 320), (48, 64)
    offsets = radial_zoom_offsets((24, 32), [(-0.3, -0.2), (0.4, 0.3)],
                                  strength=0.5, sigma=0.25)
    zoom = ZoomGrid.from_offsets(offsets, src, out)
    gen = torch.Generator().manual_seed(5)
    points = torch.rand(300, 2, generator=gen, dtype=torch.float64) * \
        torch.tensor([320.0 - 2 * margin, 240.0 - 2 * margin],
                     dtype=torch.float64) + margin
    # as boxes with sorted corners: the box transform maps them as they are
    first, second = points[0::2], points[1::2]
    boxes = torch.cat([torch.minimum(first, second),
                       torch.maximum(first, second)], dim=1)
    return zoom, boxes.reshape(-1, 2)


def test_radial_nearest_is_the_brute_force_nearest_corner():
    """Queries over the whole source: the border corners too, which the
    linear extension places."""
    zoom, queries = radial_case(margin=0.0)
    nodes = extended_centres(zoom)
    j, i = torch.meshgrid(torch.arange(65.0, dtype=torch.float64),
                          torch.arange(49.0, dtype=torch.float64),
                          indexing='xy')
    lattice = torch.stack([j, i], dim=-1).reshape(-1, 2)
    mapped = bilinear_map(nodes, lattice)
    distance = (mapped[None] - queries[:, None]).pow(2).sum(-1)
    best = distance.argmin(1)
    got = zoom.nearest_corner(0, queries.float())
    # the same corner, or (a float tie) one exactly as near
    picked = got[:, 1] * 65 + got[:, 0]
    gap = distance.gather(1, picked[:, None])[:, 0] - distance.min(1).values
    assert (gap <= 1e-6).all()
    assert (picked == best).float().mean() > 0.99
    # the box transform moves each corner there (min_size 0: no hold;
    # two corners that cross on the canvas are sorted)
    boxes = queries.float().reshape(-1, 4)
    zoomed = zoom.to_zoomed([boxes], mode='nearest', min_size=0.0)[0]
    torch.testing.assert_close(
        zoomed.double(), sort_corners(lattice[picked].reshape(-1, 4)),
        atol=0, rtol=0)


def test_radial_exact_is_the_brute_force_preimage():
    """Exact: the canvas point that the bilinear map sends onto the query,
    within a 1/4 px search of the whole canvas and with a residual of
    float rounding."""
    zoom, queries = radial_case()
    nodes = extended_centres(zoom)
    step = 0.25
    fx = torch.arange(0.0, 64.0 + step / 2, step, dtype=torch.float64)
    fy = torch.arange(0.0, 48.0 + step / 2, step, dtype=torch.float64)
    px, py = torch.meshgrid(fx, fy, indexing='xy')
    fine = torch.stack([px, py], dim=-1).reshape(-1, 2)
    mapped = bilinear_map(nodes, fine)
    brute = torch.cat([fine[(mapped[None] - q[:, None]).pow(2).sum(-1)
                            .argmin(1)] for q in queries.split(25)])
    got = zoom.points_to_zoomed(0, queries.float(), mode='exact').double()
    residual = (bilinear_map(nodes, got) - queries).norm(dim=1)
    assert residual.max() < 2e-3  # source px
    # a 1/4 px lattice point is within ~0.2 canvas px of the true
    # preimage where the map is no more than ~2x anisotropic
    assert (got - brute).abs().max() < 0.3
    assert (got - got.round()).abs().max() > 0.3  # not the nearest corner
