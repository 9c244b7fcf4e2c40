"""The separable fast path of the grid searches gives the pyramid's answers
exactly, and is taken exactly where the points are separable."""
import pytest
import torch

from zoomdet_mm.structures import ZoomGrid
from zoomdet_mm.structures.box_transforms import invert_bilinear
from zoomdet_mm.structures.grid_search import (BoundsPyramid,
                                               SeparableLattice,
                                               lattice_search)


def separable_grid():
    gen = torch.Generator().manual_seed(0)
    return ZoomGrid.from_axis_densities(
        torch.rand(1, 20, generator=gen) + 0.3,
        torch.rand(1, 15, generator=gen) + 0.3, (300, 400), (96, 128))


def test_it_is_chosen_for_separable_grids_only():
    grid = separable_grid()
    assert isinstance(grid.corner_pyramid(0), SeparableLattice)
    assert isinstance(grid.centre_pyramid(0), SeparableLattice)
    uniform = ZoomGrid.uniform((300, 400), (96, 128), batch_size=1)
    assert isinstance(uniform.corner_pyramid(0), SeparableLattice)
    offsets = torch.zeros(1, 2, 12, 16)
    offsets[0, 0, 5, 7] = 0.1
    bent = ZoomGrid.from_offsets(offsets, (300, 400), (96, 128))
    assert isinstance(bent.corner_pyramid(0), BoundsPyramid)
    folded = uniform.points(0).flip(1)  # decreasing columns
    assert isinstance(lattice_search(folded), BoundsPyramid)


def test_nearest_equals_the_pyramid_ties_included():
    gen = torch.Generator().manual_seed(1)
    for corners in (separable_grid().corners(0),
                    ZoomGrid.uniform((60, 80), (60, 80),
                                     batch_size=1).corners(0)):
        queries = torch.rand(4000, 2, generator=gen) * torch.tensor(
            [420., 320.]) - 10
        # ties: queries on the lattice and halfway between its points
        queries = torch.cat([queries, corners.reshape(-1, 2)[::7],
                             (corners[:-1, :-1] + corners[1:, 1:]).reshape(
                                 -1, 2)[::5] / 2])
        fast, slow = lattice_search(corners), BoundsPyramid(corners)
        assert isinstance(fast, SeparableLattice)
        assert torch.equal(fast.nearest(queries), slow.nearest(queries))


def test_covered_equals_the_pyramid():
    points = separable_grid().points(0)
    gen = torch.Generator().manual_seed(2)
    xy = torch.rand(300, 2, generator=gen) * torch.tensor([400., 300.])
    rects = torch.cat([xy, xy + torch.rand(300, 2, generator=gen) * 30], 1)
    rects[0] = torch.tensor([50., 50., 40., 60.])  # empty
    fast = lattice_search(points).covered(rects)
    slow = BoundsPyramid(points).covered(rects)
    as_set = [set(zip(o.tolist(), p.tolist())) for o, p in (fast, slow)]
    assert as_set[0] == as_set[1] and len(as_set[0]) > 1000
    assert len(fast[0]) == len(as_set[0])  # no point twice


def test_exact_inverse_equals_the_bilinear_one():
    """The separable grid's exact box transform (one binary search per
    axis) gives the general Newton inversion's answers: inside, on the
    half-cell border extension, and the nearest-corner fallback beyond."""
    grid = separable_grid()
    gen = torch.Generator().manual_seed(3)
    points = torch.cat([
        torch.rand(3000, 2, generator=gen) * torch.tensor([440., 340.]) - 20,
        grid.corners(0).reshape(-1, 2)[::11],  # the lattice itself
        torch.tensor([[0., 0.], [400., 300.], [0., 300.], [-3., 150.]])])
    fast = grid.points_to_zoomed(0, points, mode='exact')
    corner = grid.nearest_corner(0, points)
    slow = invert_bilinear(grid, 0, points, corner, corner.float())
    torch.testing.assert_close(fast, slow, atol=1e-4, rtol=0)
    # beyond the source (a fifth of the random points) the nearest corner
    # is kept; inside, the inverse is sub-pixel
    beyond = ((points < 0) | (points > torch.tensor([400., 300.]))).any(1)
    assert torch.equal(fast[beyond], corner[beyond].float())
    assert (fast[:3000][~beyond[:3000]] != corner[:3000][
        ~beyond[:3000]].float()).all()


def test_grid_axes_build_the_searches_the_grid_would():
    """A ``from_axis_densities`` grid carries its axes, and the searches
    built from them (no test of the whole grid, no corner lattice) are
    the ones its grid gives: the same lattice values, the same boxes both
    ways and the same zoom ratios, in a padded batch, after ``detach``
    and per image."""
    gen = torch.Generator().manual_seed(4)
    grid = ZoomGrid.from_axis_densities(
        torch.rand(2, 20, generator=gen) * 3 + 0.3,
        torch.rand(2, 15, generator=gen) * 3 + 0.3,
        [(300, 400), (280, 390)], [(60, 80), (55, 77)],
        out_pad_shape=(64, 80))
    assert grid.axes is not None
    plain = ZoomGrid(grid.grid, grid.src_shapes, grid.out_shapes)
    for i in range(2):
        for fast, slow in ((grid.corner_pyramid(i),
                            lattice_search(grid.corners(i))),
                           (grid.centre_pyramid(i), plain.centre_pyramid(i))):
            assert isinstance(fast, SeparableLattice)
            assert torch.equal(fast.xs, slow.xs)
            assert torch.equal(fast.ys, slow.ys)
    boxes = [torch.tensor([[10., 20., 30., 45.], [0., 0., 400., 300.],
                           [100.5, 3.2, 104.1, 9.9]]),
             torch.tensor([[5., 5., 9., 9.], [385., 270., 390., 280.]])]
    for copy in (grid, grid.detach()):
        for mode in ('nearest', 'exact'):
            for got, want in zip(copy.to_zoomed(boxes, mode),
                                 plain.to_zoomed(boxes, mode)):
                assert torch.equal(got, want)
        for got, want in zip(copy.magnification(boxes),
                             plain.magnification(boxes)):
            assert torch.equal(got, want)
    one = grid[1]
    assert tuple(one.axes[0].shape) == (1, 77)
    assert tuple(one.axes[1].shape) == (1, 55)
    assert torch.equal(one.to_zoomed(boxes[1:], 'exact')[0],
                       plain.to_zoomed(boxes, 'exact')[1])


def test_axes_of_another_shape_are_refused():
    grid = separable_grid()
    u, v = grid.axes
    with pytest.raises(ValueError, match=r'axes must be \(B, W\)'):
        ZoomGrid(grid.grid, grid.src_shapes, grid.out_shapes, axes=(v, u))
