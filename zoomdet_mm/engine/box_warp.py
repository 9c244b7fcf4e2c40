"""The forward hook that moves a detector's outputs out of the zoom.

mmengine calls ``after_val_iter`` only after ``evaluator.process`` and has
no hook point between a detector's losses and ``parse_losses``, so the
outputs are fixed by a PyTorch forward hook on the detector itself: it sees
the loss dict and the predictions before anyone else, through DDP and TTA
wrappers alike (ARCHITECTURE.md sec. 2).

LZU (``box_space='uniform'``) adds a forward *pre*-hook: it binds each data
sample's ``zoom_feature_grid`` to every ``LZUBackbone`` of the detector for
that forward, and the forward hook (``always_call``: also when the forward
raises) unbinds them. The grids travel with the call, never as state that
outlives it.
"""
import functools
from contextlib import contextmanager
from typing import Any, Dict, Iterator, List, Optional, Tuple

import torch.nn as nn
from torch.utils.hooks import RemovableHandle

from ..models import ZoomDetDataPreprocessor
from ..models.grid_binding import Binding, GridBindingMixin

_HANDLE = '_zoomdet_box_warp_handle'
_PRE_HANDLE = '_zoomdet_feature_grid_handle'

_NO_LZU = (
    "ZoomDetDataPreprocessor(box_space='uniform') (LZU) leaves the boxes in "
    'the uniform canvas while the image is zoomed, so the features must be '
    'unzoomed (or the head map its outputs back), but the detector has no '
    "LZUBackbone and no FoveaFCOSHead: wrap the backbone: backbone=dict("
    "type='LZUBackbone', backbone=<the backbone's dict>), or use "
    "bbox_head=dict(type='FoveaFCOSHead', ...) (FOVEA's original-space "
    "training), or set box_space='zoomed'.")


def zoom_preprocessor(detector: nn.Module
                      ) -> Optional[ZoomDetDataPreprocessor]:
    """The detector's ``ZoomDetDataPreprocessor``, also inside mmdet's
    ``MultiBranchDataPreprocessor``; None without one."""
    pre = getattr(detector, 'data_preprocessor', None)
    inner = getattr(pre, 'data_preprocessor', None)
    for candidate in (pre, inner):
        if isinstance(candidate, ZoomDetDataPreprocessor):
            return candidate
    return None


def unwrap_detector(model: nn.Module) -> nn.Module:
    """The detector inside DDP / FSDP / TTA wrappers (their ``module``)."""
    while zoom_preprocessor(model) is None and hasattr(model, 'module'):
        model = model.module
    return model


def _samples(data_samples: Any) -> List[Any]:
    """The data samples of a batch: a list, or mmdet's multi-branch dict of
    lists (every branch went through the zoom)."""
    if isinstance(data_samples, dict):
        return [s for branch in data_samples.values() for s in branch]
    return list(data_samples)


def lzu_backbones(detector: nn.Module) -> List[GridBindingMixin]:
    """Every module of the detector that unzooms by the samples' grids:
    ``LZUBackbone`` s and ``FoveaFCOSHead`` s (``GridBindingMixin``)."""
    return [m for m in detector.modules()
            if isinstance(m, GridBindingMixin)]


def _uniform_boxes(preprocessor: Optional[ZoomDetDataPreprocessor]) -> bool:
    return (preprocessor is not None and preprocessor.enabled
            and preprocessor.box_space == 'uniform')


def _bindings(detector: nn.Module, inputs: Any, data_samples: Any
              ) -> Optional[List[Binding]]:
    """What the detector's ``LZUBackbone`` s get for one forward: one
    ``(inputs, grids)`` per batch (per branch of a multi-branch batch);
    ``[(None, None)]`` (features pass through) when the preprocessor is
    disabled; None when the samples are not given but the caller holds
    grids bound (``feature_grids``).

    Raises:
        RuntimeError: naming the fix, when the detector has no
            ``LZUBackbone``, no samples are given, or a sample carries no
            ``zoom_feature_grid``.
    """
    preprocessor = zoom_preprocessor(detector)
    backbones = lzu_backbones(detector)
    if preprocessor is not None and not preprocessor.enabled:
        return [(None, None)]  # the plain detector: nothing to unzoom
    if not backbones:
        raise RuntimeError(_NO_LZU)
    if data_samples is None:
        if all(b.grids_held for b in backbones):
            return None
        raise RuntimeError(
            "box_space='uniform': the detector was called without "
            'data_samples, but its LZUBackbone needs the zoom_feature_grid '
            'that each sample returned by ZoomDetDataPreprocessor carries: '
            'call model(inputs, data_samples, mode=...), or run the call '
            'inside zoomdet_mm.engine.box_warp.feature_grids(model, inputs, '
            'data_samples)')
    if isinstance(data_samples, dict):
        branches = list(data_samples.items())
    else:
        branches = [(None, data_samples)]
    bindings = []
    for name, samples in branches:
        missing = [i for i, s in enumerate(samples)
                   if 'zoom_feature_grid' not in s]
        if missing:
            where = '' if name is None else f' of branch {name!r}'
            raise RuntimeError(
                f'samples {missing}{where} carry no zoom_feature_grid: they '
                "did not pass through ZoomDetDataPreprocessor(box_space="
                "'uniform') (or their grid was released after a prediction:"
                ' run the preprocessor again)')
        x = inputs.get(name) if isinstance(inputs, dict) else inputs
        bindings.append((x, [s.zoom_feature_grid for s in samples]))
    return bindings


@contextmanager
def feature_grids(model: nn.Module, inputs: Any,
                  data_samples: Any) -> Iterator[None]:
    """Hold the samples' ``zoom_feature_grid`` bound to the detector's
    ``LZUBackbone`` s for a block: for calls that bypass the detector's
    forward hooks (``extract_feat``, ``predict``, ``loss``) or that cannot
    pass the samples (a FLOPs counter tracing ``model(inputs)``)::

        data = model.data_preprocessor(batch, False)
        with feature_grids(model, data['inputs'], data['data_samples']):
            feats = model.extract_feat(data['inputs'])

    A forward through the hooks with samples binds its own grids over
    these for its duration. A detector that is not LZU's runs the block
    as it is.
    """
    detector = unwrap_detector(model)
    preprocessor = zoom_preprocessor(detector)
    if preprocessor is None or (preprocessor.enabled
                                and preprocessor.box_space != 'uniform'):
        yield  # nothing to bind (no zoom, or boxes zoomed with the image)
        return
    bindings = _bindings(detector, inputs, data_samples)
    backbones = lzu_backbones(detector)
    for backbone in backbones:
        backbone.hold_grids(bindings)
    try:
        yield
    finally:
        for backbone in backbones:
            backbone.hold_grids(None)


def _unbind_feature_grids(detector: nn.Module) -> None:
    for backbone in lzu_backbones(detector):
        backbone.unbind_grids()


def _feature_grid_pre_hook(detector: nn.Module, args: Tuple,
                           kwargs: Dict[str, Any]) -> None:
    """Bind the samples' grids to the LZUBackbones for this forward."""
    preprocessor = zoom_preprocessor(detector)
    if preprocessor is None or (preprocessor.enabled
                                and preprocessor.box_space != 'uniform'):
        return None  # box_space='zoomed': nothing to bind
    inputs = kwargs.get('inputs', args[0] if args else None)
    samples = kwargs.get('data_samples', args[1] if len(args) > 1 else None)
    bindings = _bindings(detector, inputs, samples)
    if bindings is not None:
        for backbone in lzu_backbones(detector):
            backbone.bind_grids(bindings)
    return None


def _box_warp_hook(detector: nn.Module, args: Tuple, kwargs: Dict[str, Any],
                   output: Any, keep_grid: bool = False) -> Any:
    preprocessor = zoom_preprocessor(detector)
    if preprocessor is not None and (not preprocessor.enabled
                                     or preprocessor.box_space == 'uniform'):
        _unbind_feature_grids(detector)
    if output is None:
        return None  # the forward (or a pre-hook) raised: always_call
    if preprocessor is None or not preprocessor.enabled:
        return None
    mode = kwargs.get('mode', args[2] if len(args) > 2 else 'tensor')
    if mode == 'loss':
        samples = kwargs.get('data_samples', args[1] if len(args) > 1 else
                             None)
        output.update(preprocessor.loss_zoom(_samples(samples)))
        return output
    if mode == 'predict':
        preprocessor.restore_predictions(output, keep_grid=keep_grid)
        return output
    return None  # 'tensor': raw head outputs, in canvas space by definition


def attach(model: nn.Module, keep_grid: bool = False) -> RemovableHandle:
    """Install the box-warp forward hook on a ZoomDet detector.

    Training losses gain ``loss_zoom`` (and the ``zoom_ratio`` and
    ``zoom_unseen_boxes`` log values); predictions come back in
    original-image coordinates. With ``box_space='uniform'`` (LZU) a
    forward pre-hook also binds each sample's ``zoom_feature_grid`` to the
    detector's ``LZUBackbone`` for every forward (the forward hook, called
    also when the forward raises, unbinds them). Idempotent: a second call
    returns the installed hook (re-installed, with this ``keep_grid``, if
    it differs).

    Args:
        model: the detector, or a wrapper of it (DDP, TTA).
        keep_grid: keep each predicted sample's full-resolution
            ``zoom_grid`` (for pictures); released by default so that a
            long evaluation does not hold one per image.

    Returns:
        the hook's handle (``handle.remove()`` or ``detach`` removes it;
        the preprocessor notices either).

    Raises:
        TypeError: when the detector's data preprocessor is not a
            ``ZoomDetDataPreprocessor``.
        RuntimeError: when it has ``box_space='uniform'`` but the detector
            has no ``LZUBackbone``.
    """
    detector = unwrap_detector(model)
    preprocessor = zoom_preprocessor(detector)
    if preprocessor is None:
        found = getattr(detector, 'data_preprocessor', None)
        raise TypeError(
            'BoxWarpHook / zoomdet_mm.attach needs a detector whose '
            "data_preprocessor is ZoomDetDataPreprocessor, got "
            f'{type(found).__name__}: set model.data_preprocessor.'
            "type='ZoomDetDataPreprocessor' in the config")
    if _uniform_boxes(preprocessor) and not lzu_backbones(detector):
        raise RuntimeError(_NO_LZU)
    handle = getattr(detector, _HANDLE, None)
    installed = handle is not None and handle.id in detector._forward_hooks
    if installed and getattr(handle, 'keep_grid', False) != keep_grid:
        handle.remove()
        installed = False
    if not installed:
        handle = detector.register_forward_hook(
            functools.partial(_box_warp_hook, keep_grid=keep_grid),
            with_kwargs=True, always_call=True)
        handle.keep_grid = keep_grid
        setattr(detector, _HANDLE, handle)
    pre = getattr(detector, _PRE_HANDLE, None)
    if pre is None or pre.id not in detector._forward_pre_hooks:
        setattr(detector, _PRE_HANDLE, detector.register_forward_pre_hook(
            _feature_grid_pre_hook, with_kwargs=True))
    preprocessor.bind_hook(detector, handle.id)
    return handle


def detach(model: nn.Module) -> None:
    """Remove the hooks installed by ``attach`` (a no-op without them)."""
    detector = unwrap_detector(model)
    for name in (_HANDLE, _PRE_HANDLE):
        handle = getattr(detector, name, None)
        if handle is not None:
            handle.remove()
            setattr(detector, name, None)
    _unbind_feature_grids(detector)
    preprocessor = zoom_preprocessor(detector)
    if preprocessor is not None:
        preprocessor.bind_hook(None)
