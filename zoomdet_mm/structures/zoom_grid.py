"""ZoomGrid: the map from the zoomed canvas to the source image, both ways.

For each image of a batch the grid ``T`` holds, at every output (canvas)
pixel centre ``(x + 0.5, y + 0.5)``, the continuous source position
``(u, v)`` sampled there (paper eq. 1-2, 5-6). Between pixel centres ``T``
is bilinear, and beyond the outermost centres it is extended linearly (not
clamped), so the canvas border ``x = 0, x = w_out`` maps to the source border
in the uniform case and edge boxes transform exactly.

Box corners lie on pixel boundaries (mmdet's convention), so the lookup
table of the corner-aligned forward transform (paper eq. 15-17) is ``T`` on
the lattice of canvas pixel *corners* ``(j, i), 0 <= j <= w, 0 <= i <= h``:
a box then maps exactly under the identity and integer scales, and each
corner lands within half a canvas pixel of its exact image under a uniform
resize. (A lattice of pixel centres would shift every integer box by half a
pixel even under the identity.)

Forward and backward of every mapping stand side by side:

========================  ===========================  ====================
what                      source -> zoomed             zoomed -> source
========================  ===========================  ====================
pixels                    ``warp`` (resampling)        ``unwarp``
features (per level)      ``zoom_features``            ``unzoom_features``
points                    ``points_to_zoomed``         ``points_to_source``
boxes                     ``to_zoomed`` (eq. 15-17)    ``to_source``
========================  ===========================  ====================

(``unzoom_features`` takes features of the zoomed canvas back onto the
uniform layout, LZU; ``zoom_features`` does the converse, ZoomDet-rb.)
Plus ``magnification`` (eq. 9), the differentiable zoom ratio of boxes,
``box_magnification``, the area ratio of their transformed boxes (the
paper's ZR metric), and ``pixel_magnification``.
Grids come from offsets (``from_offsets``, the paper's parametrisation),
from per-axis sampling densities (``from_axis_densities``: separable and
fold-free) or from source positions on a coarse lattice (``from_lattice``:
the saliency attraction of ``saliency.attraction``).

The class is the interface; the maths lives beside it, one module per seam:
``grid_constructors`` (the grids), ``resampling`` (images and features),
``box_transforms`` (points and boxes) and ``magnification`` (zoom ratios).

Shapes are ``(h, w)`` pixels. Batches may mix valid sizes inside one padded
tensor: image ``i`` occupies the top-left ``src_shapes[i]`` of the source
tensor and the top-left ``out_shapes[i]`` of the canvas; padding is never
sampled and the canvas padding is left at ``padding_value``.
"""
import math
from typing import List, Optional, Sequence, Tuple, Union

import torch
from torch import Tensor

from . import box_transforms, grid_constructors, magnification, resampling
from .grid_layout import Shape, Shapes, as_shapes
from .grid_search import Search

__all__ = ['ZoomGrid']


class ZoomGrid:
    """The output-pixel -> source-position map of a batch of images.

    Args:
        grid: ``(B, H_pad, W_pad, 2)`` source positions ``(u, v)`` in
            continuous source pixels, of each canvas pixel centre; only the
            top-left ``out_shapes[i]`` of image ``i`` is meaningful. Kept in
            at least float32.
        src_shapes: the valid source ``(h, w)`` of each image.
        out_shapes: the valid canvas ``(h, w)`` of each image, each side at
            least 2 pixels.
        axes: for a separable grid, ``(u, v)``: ``(B, W_pad)`` source ``u``
            of each canvas column and ``(B, H_pad)`` source ``v`` of each
            row, ``grid[b, i, j] == (u[b, j], v[b, i])``
            (``from_axis_densities`` gives them). The searches of the box
            transforms and of ``magnification`` are then built from them
            instead of from the whole grid (the same answers). ``None``:
            any grid.
    """

    def __init__(self, grid: Tensor, src_shapes: Shapes,
                 out_shapes: Shapes,
                 axes: Optional[Tuple[Tensor, Tensor]] = None) -> None:
        if grid.ndim != 4 or grid.shape[-1] != 2:
            raise ValueError('grid must be (B, H, W, 2), got '
                             f'{tuple(grid.shape)}')
        if not grid.is_floating_point():
            raise TypeError(f'grid must be floating point, got {grid.dtype}')
        batch = grid.shape[0]
        self.grid = grid.to(torch.promote_types(grid.dtype, torch.float32))
        self.src_shapes = as_shapes(src_shapes, batch)
        self.out_shapes = as_shapes(out_shapes, batch)
        for (h, w) in self.out_shapes:
            if h < 2 or w < 2 or h > grid.shape[1] or w > grid.shape[2]:
                raise ValueError(
                    f'output shape {(h, w)} must be at least 2x2 and fit '
                    f'the grid of {tuple(grid.shape[1:3])}')
        for (h, w) in self.src_shapes:
            if h < 1 or w < 1:
                raise ValueError(f'empty source shape {(h, w)}')
        if axes is not None:
            u, v = axes
            if tuple(u.shape) != (batch, grid.shape[2]) or \
                    tuple(v.shape) != (batch, grid.shape[1]):
                raise ValueError(
                    f'axes must be (B, W) and (B, H) for a grid of '
                    f'{tuple(grid.shape)}, got {tuple(u.shape)} and '
                    f'{tuple(v.shape)}')
            axes = (u.to(self.grid.dtype), v.to(self.grid.dtype))
        self.axes = axes
        # Search structures, built on first use (no grad): over the corner
        # lattice for the nearest-neighbour transform, over the pixel
        # centres for the windows of the magnification.
        self._corner_pyramids: List[Optional[Search]] = [None] * batch
        self._centre_pyramids: List[Optional[Search]] = [None] * batch

    # ------------------------------------------------------------------
    # construction (grid_constructors)
    # ------------------------------------------------------------------
    @classmethod
    def from_offsets(cls, offsets: Optional[Tensor], src_shape: Shapes,
                     out_shape: Shapes,
                     out_pad_shape: Optional[Shape] = None,
                     batch_size: Optional[int] = None) -> 'ZoomGrid':
        """Grid = uniform resize + offsets (paper eq. 5-6).

        Args:
            offsets: ``(B, 2, h, w)`` offsets ``(du, dv)`` of any resolution,
                covering the whole padded canvas ``out_pad_shape``; they are
                upsampled bilinearly (``align_corners=False``). Unit: the
                normalised coordinates of ``grid_sample``, i.e. a fraction of
                *half* the image's valid source width (``du``) or height
                (``dv``): ``du = 1`` moves a sample by ``w_src / 2`` source
                pixels. Zero offsets give the uniform resize. ``None`` means
                zero offsets.
            src_shape: valid source ``(h, w)``, one for all or one per image.
            out_shape: valid canvas ``(h, w)``, one for all or one per image.
            out_pad_shape: ``(H, W)`` of the padded canvas; defaults to the
                largest ``out_shape``.
            batch_size: needed only when ``offsets`` is None and the shapes
                are single tuples.

        Raises:
            ValueError: for non-finite offsets or inconsistent shapes.
        """
        return cls(*grid_constructors.offset_grid(
            offsets, src_shape, out_shape, out_pad_shape, batch_size))

    @classmethod
    def from_axis_densities(cls, density_x: Tensor, density_y: Tensor,
                            src_shape: Shapes, out_shape: Shapes,
                            out_pad_shape: Optional[Shape] = None
                            ) -> 'ZoomGrid':
        """A separable, fold-free zoom: canvas column ``x`` samples source
        column ``u(x)`` and canvas row ``y`` source row ``v(y)``.

        Each axis is zoomed by a positive density (sampling rate): a canvas
        pixel spans source length proportional to ``1 / density`` there,
        scaled so the valid canvas spans the valid source exactly. ``u``
        and ``v`` are therefore strictly increasing (no fold), axis-aligned
        boxes stay axis-aligned boxes (no shear), and equal densities give
        the uniform resize.

        Args:
            density_x: ``(B, n)`` positive densities over ``n`` equal cells
                spanning the padded canvas width (interpolated linearly to
                its pixels); larger magnifies those columns.
            density_y: ``(B, m)`` the same over the padded canvas height.
            src_shape: valid source ``(h, w)``, one for all or one per image.
            out_shape: valid canvas ``(h, w)``, one for all or one per image.
            out_pad_shape: ``(H, W)`` of the padded canvas; defaults to the
                largest ``out_shape``.

        Raises:
            ValueError: for non-positive or non-finite densities.
        """
        grid, src_shapes, out_shapes, axes = (
            grid_constructors.axis_density_grid(density_x, density_y,
                                                src_shape, out_shape,
                                                out_pad_shape))
        return cls(grid, src_shapes, out_shapes, axes=axes)

    @classmethod
    def from_lattice(cls, positions: Tensor, src_shape: Shapes,
                     out_shape: Shapes,
                     out_pad_shape: Optional[Shape] = None) -> 'ZoomGrid':
        """A grid from source positions on a coarse lattice (the saliency
        generators: ``structures.saliency.attraction``).

        Args:
            positions: ``(B, m, n, 2)`` positions ``(x, y)`` as fractions
                of each valid source (0 and 1 its edges), at the lattice
                nodes spanning each valid canvas edge to edge (node ``c`` at
                ``c / (n - 1)`` of its width); interpolated bilinearly to the
                canvas pixel centres, held at the edge values beyond the
                valid canvas. The lattice itself gives the uniform resize.
            src_shape: valid source ``(h, w)``, one for all or one per image.
            out_shape: valid canvas ``(h, w)``, one for all or one per image.
            out_pad_shape: ``(H, W)`` of the padded canvas; defaults to the
                largest ``out_shape``.

        Raises:
            ValueError: for a lattice smaller than 2 x 2 or non-finite
                positions.
        """
        return cls(*grid_constructors.lattice_grid(
            positions, src_shape, out_shape, out_pad_shape))

    @classmethod
    def uniform(cls, src_shape: Shapes, out_shape: Shapes,
                out_pad_shape: Optional[Shape] = None,
                batch_size: Optional[int] = None,
                device: Optional[torch.device] = None) -> 'ZoomGrid':
        """The plain resize of each source onto its canvas."""
        grid = cls.from_offsets(None, src_shape, out_shape, out_pad_shape,
                                batch_size)
        if device is not None:
            grid = grid.to(device)
        return grid

    # ------------------------------------------------------------------
    # the batch: devices, views, shapes
    # ------------------------------------------------------------------
    def to(self, device: Union[str, torch.device]) -> 'ZoomGrid':
        """The same map on ``device``."""
        axes = None if self.axes is None else tuple(a.to(device)
                                                    for a in self.axes)
        return ZoomGrid(self.grid.to(device), self.src_shapes,
                        self.out_shapes, axes)

    def detach(self) -> 'ZoomGrid':
        """The same map, cut from the graph of whatever made it."""
        axes = None if self.axes is None else tuple(a.detach()
                                                    for a in self.axes)
        return ZoomGrid(self.grid.detach(), self.src_shapes, self.out_shapes,
                        axes)

    def __deepcopy__(self, memo: dict) -> 'ZoomGrid':
        # A ZoomGrid is never modified, so copies may share it: mmdet deep-
        # copies data samples (e.g. for the RPN), and each would otherwise
        # duplicate a full-resolution grid.
        return self

    def __len__(self) -> int:
        return self.grid.shape[0]

    def __getitem__(self, index: int) -> 'ZoomGrid':
        """The one-image grid of ``index``, cropped to its valid canvas."""
        h, w = self.out_shapes[index]
        axes = None if self.axes is None else (
            self.axes[0][index:index + 1, :w],
            self.axes[1][index:index + 1, :h])
        return ZoomGrid(self.grid[index:index + 1, :h, :w],
                        [self.src_shapes[index]], [self.out_shapes[index]],
                        axes)

    @property
    def out_pad_shape(self) -> Shape:
        """``(H_pad, W_pad)`` of the padded canvas."""
        return tuple(self.grid.shape[1:3])

    def uniform_scale(self, index: int) -> Tuple[float, float]:
        """Source pixels per canvas pixel ``(x, y)`` of the plain resize."""
        (hs, ws), (ho, wo) = self.src_shapes[index], self.out_shapes[index]
        return ws / wo, hs / ho

    def points(self, index: int) -> Tensor:
        """``(h, w, 2)`` source positions of image ``index``'s valid canvas
        pixel centres (a view of the grid, differentiable)."""
        h, w = self.out_shapes[index]
        return self.grid[index, :h, :w]

    def corners(self, index: int) -> Tensor:
        """``(h + 1, w + 1, 2)`` source positions of image ``index``'s
        canvas pixel corners ``(j, i)``: the piecewise-bilinear map at the
        lattice of pixel boundaries, extended linearly at the border (the
        lookup table of the forward box transform; not differentiable)."""
        return box_transforms.corner_lattice(self.points(index))

    def corner_pyramid(self, index: int) -> Search:
        """Nearest-neighbour search over the corner lattice (cached)."""
        if self._corner_pyramids[index] is None:
            self._corner_pyramids[index] = box_transforms.corner_search(
                self.points(index), self._axes_of(index))
        return self._corner_pyramids[index]

    def centre_pyramid(self, index: int) -> Search:
        """Block bounds of the mapped pixel centres (cached)."""
        if self._centre_pyramids[index] is None:
            self._centre_pyramids[index] = magnification.centre_search(
                self.points(index), self._axes_of(index))
        return self._centre_pyramids[index]

    def _axes_of(self, index: int) -> Optional[Tuple[Tensor, Tensor]]:
        """Image ``index``'s ``(w,)`` column ``u`` and ``(h,)`` row ``v``
        (detached) where the grid is separable, else None."""
        if self.axes is None:
            return None
        h, w = self.out_shapes[index]
        return (self.axes[0][index, :w].detach(),
                self.axes[1][index, :h].detach())

    # ------------------------------------------------------------------
    # pixels: source -> zoomed and zoomed -> source (resampling)
    # ------------------------------------------------------------------
    def warp(self, images: Tensor, padding_value: float = 0.0,
             mode: str = 'bilinear') -> Tensor:
        """Resampling of source images onto the canvas.

        Args:
            images: ``(B, C, H_src_pad, W_src_pad)``; image ``i`` valid in
                its top-left ``src_shapes[i]``.
            padding_value: written to the canvas outside each valid region.
            mode: ``'bilinear'`` (images) or ``'nearest'`` (label maps and
                masks: each canvas pixel takes the source pixel its centre
                falls in, so labels are never blended).

        Returns:
            ``(B, C, H_pad, W_pad)`` in ``promote(images.dtype, float32)``.
            Samples beyond the outermost source pixel centres take the edge
            pixel (as ``F.interpolate`` does), never padding.
        """
        return resampling.warp(self, images, padding_value, mode)

    def unwarp(self, index: int, canvas: Tensor, mode: str = 'bilinear',
               size: Optional[Shape] = None, step: int = 4) -> Tensor:
        """Resampling of canvas images back onto image ``index``'s source
        (the inverse of ``warp``: predicted masks and segmentation maps).
        Each output pixel takes the canvas value at its preimage under the
        grid (how: ``resampling.unwarp``).

        Args:
            index: the image of the batch.
            canvas: ``(N, C, h, w)``: ``N`` maps on image ``index``'s valid
                canvas ``out_shapes[index]`` (``h, w``).
            mode: ``'bilinear'`` (probabilities) or ``'nearest'`` (labels).
            size: ``(H, W)`` of the output: the source resized uniformly to
                it (e.g. the original image); ``None``: the source.
            step: the spacing of the exactly inverted lattice, in output
                pixels (1: every pixel).

        Returns:
            ``(N, C, H, W)`` in ``promote(canvas.dtype, float32)``.
        """
        return resampling.unwarp(self, index, canvas, mode, size, step)

    def zoom_features(self, features: Tensor, stride: float) -> Tensor:
        """Resample feature maps computed on the *uniform* resize onto the
        zoomed canvas (ZoomDet-rb's zoom), at one pyramid level: what the
        features of ``warp``'s canvas would be if features commuted with
        the warp (how: ``resampling.zoom_features``). A uniform grid gives
        the features back (to float rounding).

        Args:
            features: ``(B, C, H_f, W_f)`` features of the padded uniform
                canvas batch, cell ``(r, c)`` covering canvas pixels
                ``[c s, (c + 1) s)``; image ``i`` shows its source resized
                uniformly to ``out_shapes[i]``.
            stride: ``s``, canvas pixels per feature cell.

        Returns:
            ``(B, C, H_f, W_f)`` in the features' dtype, differentiable in
            the features and in the grid (the detection loss reaches the
            zoom through the sampling positions).
        """
        return resampling.zoom_features(self, features, stride)

    def unzoom_features(self, features: Tensor, stride: float,
                        step: float = 8.0) -> Tensor:
        """Resample feature maps computed on the zoomed canvas back onto the
        uniform layout (LZU's unzoom), at one pyramid level: each cell reads
        the zoomed canvas where the uniform resize's source point is shown
        (how: ``resampling.unzoom_features``). A uniform grid gives the
        features back (to float rounding).

        Args:
            features: ``(B, C, H_f, W_f)`` features of the padded canvas
                batch, cell ``(r, c)`` covering canvas pixels
                ``[c s, (c + 1) s)``.
            stride: ``s``, canvas pixels per feature cell.
            step: the spacing of the exactly inverted lattice, canvas
                pixels.

        Returns:
            ``(B, C, H_f, W_f)`` in the features' dtype; the sampling
            positions carry no gradient, the features do.
        """
        return resampling.unzoom_features(self, features, stride, step)

    def uniform_inverse(self, step: float, extent: Tuple[float, float]
                        ) -> Tensor:
        """``(B, 2, n_y, n_x)`` zoomed canvas positions of the source points
        that the uniform resize shows at canvas points ``(k step, l step)``,
        the lattice covering ``extent`` ``(h, w)`` (canvas pixels); cached
        per step and extent, so all feature levels share one."""
        key = (float(step), int(math.ceil(extent[0] / step)),
               int(math.ceil(extent[1] / step)))
        # setdefault: the cache is made on first use, not in __init__
        cache = self.__dict__.setdefault('_inverse_cache', {})
        if key not in cache:
            cache[key] = resampling.uniform_inverse(self, step, key[1] + 1,
                                                    key[2] + 1)
        return cache[key]

    # ------------------------------------------------------------------
    # points: source -> zoomed and zoomed -> source (box_transforms)
    # ------------------------------------------------------------------
    def points_to_zoomed(self, index: int, points: Tensor,
                         mode: str = 'nearest') -> Tensor:
        """Source points ``(P, 2)`` -> canvas points ``(P, 2)``.

        ``'nearest'``: the canvas pixel corner whose mapped position is
        nearest. ``'exact'``: the sub-pixel preimage under the
        piecewise-bilinear map, searched in the 3 x 3 cells of pixel centres
        around that corner (the extended border cells included); where no
        cell contains the point (folds, or points the map does not reach)
        the nearest corner is kept.
        """
        return box_transforms.points_to_zoomed(self, index, points, mode)

    def points_to_source(self, index: int, points: Tensor) -> Tensor:
        """Canvas points ``(P, 2)`` -> source points ``(P, 2)``: bilinear
        interpolation of the grid, linearly extended past the border."""
        return box_transforms.points_to_source(self, index, points)

    def nearest_corner(self, index: int, points: Tensor) -> Tensor:
        """``(P, 2)`` source points -> ``(P, 2)`` int64 canvas pixel corners
        ``(j, i)`` whose mapped position is nearest (paper eq. 17); ties go
        to the smallest raster index (row ``i``, then column ``j``)."""
        return box_transforms.nearest_corner(self, index, points)

    # ------------------------------------------------------------------
    # boxes: source -> zoomed and zoomed -> source (box_transforms)
    # ------------------------------------------------------------------
    def to_zoomed(self, boxes: Sequence[Tensor], mode: str = 'nearest',
                  min_size: float = 1.0) -> List[Tensor]:
        """Corner-aligned transform of source boxes to the canvas (GT).

        Each box is clipped to its source image, its two corners are mapped
        by ``points_to_zoomed`` (``mode``), and the result is clipped to the
        valid canvas and held at ``min_size`` canvas pixels; no box is
        dropped.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy source boxes.
            mode: ``'nearest'`` (paper) or ``'exact'``.
            min_size: smallest width/height kept, in canvas pixels.

        Returns:
            per image, ``(N_i, 4)`` xyxy canvas boxes (grid dtype).
        """
        return box_transforms.to_zoomed(self, boxes, mode, min_size)

    def to_source(self, boxes: Sequence[Tensor],
                  min_size: float = 0.0) -> List[Tensor]:
        """Backward transform of canvas boxes (predictions) to the source.

        Bilinear interpolation of the grid at the two corners (paper: "the
        nearest neighbor search is saved"), then clipping to the source
        image; a box is held at ``min_size`` source pixels.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy canvas boxes.
            min_size: smallest width/height kept, in source pixels.

        Returns:
            per image, ``(N_i, 4)`` xyxy source boxes (grid dtype).
        """
        return box_transforms.to_source(self, boxes, min_size)

    # ------------------------------------------------------------------
    # zoom ratios, relative to the uniform resize (magnification)
    # ------------------------------------------------------------------
    def magnification(self, boxes: Sequence[Tensor],
                      min_size: float = 1.0) -> List[Tensor]:
        """Differentiable zoom ratio of source boxes (paper eq. 9): the
        share of canvas pixels that sample each box, over its share under
        the plain resize (how: ``magnification.magnification``).

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy source boxes (clipped to the
                image; held at ``min_size`` source pixels).

        Returns:
            per image, ``(N_i,)`` zoom ratios, differentiable w.r.t. the
            grid; 1.0 for the uniform resize.
        """
        return magnification.magnification(self, boxes, min_size)

    def box_magnification(self, boxes: Sequence[Tensor],
                          mode: str = 'exact') -> List[Tensor]:
        """The paper's ZR of source boxes: the area of each transformed box
        (``to_zoomed``, ``mode``) over its area under the plain resize, so
        the uniform resize gives 1.0 (not differentiable).

        Unlike ``magnification`` (the share of canvas pixels that sample
        the box), this reads only the two corners, so it is blind to what
        the zoom does inside a box, and counts the whole box even when the
        canvas does not show part of it.

        Args:
            boxes: per image, ``(N_i, 4)`` xyxy source boxes (clipped to the
                image, held at one source pixel).
            mode: the forward transform, ``'exact'`` or ``'nearest'``.

        Returns:
            per image, ``(N_i,)`` area ratios.
        """
        return magnification.box_magnification(self, boxes, mode)

    def pixel_magnification(self, index: int) -> Tensor:
        """``(h, w)`` local area magnification at each canvas pixel of image
        ``index``, relative to the uniform resize (1.0 there): the uniform
        source area of a canvas pixel over the area it maps from,
        ``k_x k_y / |det dT/dx|`` (central differences of the grid)."""
        return magnification.pixel_magnification(self.points(index),
                                                 self.uniform_scale(index))
