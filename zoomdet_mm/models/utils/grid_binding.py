"""The explicit per-forward zoom-grid binding shared by the modules that
need each image's real zoom (LZU's backbone, FOVEA's head), or that make it
(ZoomDet-rb's ``FeatureZoomBackbone``, bound a ``FeatureZoomRequest``).

``zoomdet_mm.attach`` installs a detector forward pre-hook that binds each
data sample's ``zoom_feature_grid`` to the detector's grid-bound modules for
the duration of one forward (``bind_grids``) and a forward hook that unbinds
them, also when the forward raises; ``box_warp.feature_grids`` holds them
around calls that bypass the hooks (``hold_grids``). A module that needs
grids and finds none bound raises with the fix.
"""
from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple, Union

from torch import Tensor

from ...structures import ZoomGrid
from ..zoom_generators import ZoomLayout


@dataclass(frozen=True)
class FeatureZoomRequest:
    """What a ``FeatureZoomBackbone`` needs to make one batch's zoom and
    hand it back (``ZoomDetDataPreprocessor(zoom_on='features')``).

    Attributes:
        layout: the batch's source and canvas shapes (``small_shapes`` and
            ``downsample`` are the canvas's; the backbone puts those of its
            offset level in).
        samples: the batch's data samples, GT still in source pixels.
        training: whether the GT moves to the canvas (a ``'loss'``
            forward).
        detection_grad: whether the detection loss reaches the offsets
            through the feature warp.
        place: ``place(grid)`` gives the samples the grid (GT boxes to the
            canvas in training, zoom ratios, ``zoom_grid``), as the
            preprocessor does for an image zoom.
    """
    layout: ZoomLayout
    samples: Sequence[Any]
    training: bool
    detection_grad: bool
    place: Callable[[ZoomGrid], None]

    def __len__(self) -> int:
        return len(self.samples)


#: One bound batch: the tensor the detector was called on (None if unknown)
#: and the grid of each of its images (or, for a ``FeatureZoomBackbone``,
#: the request to make them), or ``None`` for "not zoomed" (a disabled
#: ZoomDetDataPreprocessor).
Binding = Tuple[Optional[Tensor],
                Optional[Union[List[ZoomGrid], FeatureZoomRequest]]]


class GridBindingMixin:
    """``bind_grids`` / ``unbind_grids`` / ``hold_grids`` and the lookup of
    one batch's grids. Mix into an ``nn.Module`` (no ``__init__`` needed:
    nothing is bound until the hooks bind it)."""

    _bound: Optional[List[Binding]] = None
    _held: Optional[List[Binding]] = None

    def bind_grids(self, bindings: Sequence[Binding]) -> None:
        """Bind the grids of the detector's coming forward: one
        ``(inputs, grids)`` per batch it runs on (a multi-branch batch has
        one per branch), ``grids=None`` for "not zoomed"."""
        self._bound = list(bindings)

    def unbind_grids(self) -> None:
        self._bound = None

    def hold_grids(self, bindings: Optional[Sequence[Binding]]) -> None:
        """Bind grids beyond one forward (``None`` releases them), for
        calls that bypass the detector's hooks; a hooked forward's own
        binding takes precedence while it runs."""
        self._held = None if bindings is None else list(bindings)

    @property
    def grids_bound(self) -> bool:
        return self._bound is not None or self._held is not None

    @property
    def grids_held(self) -> bool:
        return self._held is not None

    def bound_grids(self, batch_size: int, no_grids: str,
                    inputs: Optional[Tensor] = None,
                    name: Optional[str] = None
                    ) -> Optional[List[ZoomGrid]]:
        """The bound grids of a batch of ``batch_size`` images: the binding
        of the very tensor ``inputs`` (when given), else the only binding,
        else the only one of that many images.

        Raises:
            RuntimeError: ``no_grids`` when nothing is bound; naming the
                ambiguity or the size mismatch otherwise.
        """
        name = name or type(self).__name__
        bound = self._bound if self._bound is not None else self._held
        if bound is None:
            raise RuntimeError(no_grids)
        found = [] if inputs is None else [g for x, g in bound
                                           if x is inputs]
        if not found:
            found = [g for _, g in bound] if len(bound) == 1 else [
                g for _, g in bound if g is None or len(g) == batch_size]
        if len(found) != 1:
            raise RuntimeError(
                f'{name}: {len(bound)} batches (branches) are bound and '
                f'{len(found)} of them could be this batch of {batch_size} '
                'images: run it on the very tensor the detector received '
                "(each branch's inputs)")
        grids = found[0]
        if grids is not None and len(grids) != batch_size:
            raise RuntimeError(
                f'{name}: {len(grids)} zoom grids are bound but it runs on '
                f'a batch of {batch_size}: the data samples passed to the '
                'detector must be the ones ZoomDetDataPreprocessor returned '
                'with these inputs')
        return grids


__all__ = ['Binding', 'FeatureZoomRequest', 'GridBindingMixin']
