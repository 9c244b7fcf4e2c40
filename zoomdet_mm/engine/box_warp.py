"""The forward hook that moves a detector's outputs out of the zoom.

mmengine calls ``after_val_iter`` only after ``evaluator.process`` and has
no hook point between a detector's losses and ``parse_losses``, so the
outputs are fixed by a PyTorch forward hook on the detector itself: it sees
the loss dict and the predictions before anyone else, through DDP and TTA
wrappers alike (docs/design.md sec. 2).

LZU (``box_space='uniform'``) adds a forward *pre*-hook: it binds each data
sample's ``zoom_feature_grid`` to every ``LZUBackbone`` of the detector for
that forward, and the forward hook (``always_call``: also when the forward
raises) unbinds them. The grids travel with the call, never as state that
outlives it. ZoomDet-rb (``zoom_on='features'``) is bound the same way: its
``FeatureZoomBackbone`` gets each batch's ``FeatureZoomRequest`` (the
samples, and the preprocessor's ``place_zoom`` to hand the grid it makes
back).
"""
import functools
from contextlib import contextmanager
from typing import Any, Dict, Iterator, List, Optional, Tuple

import torch.nn as nn
from torch.utils.hooks import RemovableHandle

from ..models import FeatureZoomBackbone, ZoomDetDataPreprocessor
from ..models.utils.grid_binding import Binding, GridBindingMixin

_HANDLE = '_zoomdet_box_warp_handle'
_PRE_HANDLE = '_zoomdet_feature_grid_handle'

_NO_LZU = (
    "ZoomDetDataPreprocessor(box_space='uniform') (LZU) leaves the boxes in "
    'the uniform canvas while the image is zoomed, so the features must be '
    'unzoomed (or the head map its outputs back), but the detector has no '
    "LZUBackbone and no FOVEA head: wrap the backbone: backbone=dict("
    "type='LZUBackbone', backbone=<the backbone's dict>), or use FOVEA's "
    "original-space heads: bbox_head=dict(type='FoveaFCOSHead', ...) "
    "(FCOS), or rpn_head=dict(type='FoveaRPNHead', reg_decoded_bbox=True, "
    "loss_bbox=dict(type='GIoULoss', ...)) with roi_head=dict("
    "type='FoveaRoIHead', ...) (Faster R-CNN), or set box_space='zoomed'.")

_HALF_FOVEA = (
    "box_space='uniform' with {one} but {other}: a two-stage detector "
    'trains in the original space only with both, FoveaRPNHead (anchors '
    'mapped before the assignment) and FoveaRoIHead (proposals mapped '
    'before the sampling, features pooled where they are zoomed)')

_NO_FEATURE_ZOOM = (
    "ZoomDetDataPreprocessor(zoom_on='features') (ZoomDet-rb) leaves the "
    'image uniform for the backbone to zoom its own features, but the '
    'detector has no FeatureZoomBackbone: wrap the backbone: backbone='
    "dict(type='FeatureZoomBackbone', in_channels=<channels of the offset "
    "level>, backbone=<the backbone's dict>), or set zoom_on='image'.")

_STRAY_FEATURE_ZOOM = (
    'the detector has a FeatureZoomBackbone (ZoomDet-rb), which zooms its '
    'features by offsets it predicts itself, but its ZoomDetDataPreprocessor '
    "has zoom_on='image' and would zoom the image as well: set model."
    "data_preprocessor.zoom_on='features' (and offset_net=None), or use the "
    'plain backbone.')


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


def grid_bound_modules(detector: nn.Module) -> List[GridBindingMixin]:
    """Every module of the detector bound per forward
    (``GridBindingMixin``): ``LZUBackbone`` s and FOVEA's heads
    (``FoveaFCOSHead``, ``FoveaRPNHead``, ``FoveaRoIHead``), which
    unzoom by the samples' grids, and ZoomDet-rb's
    ``FeatureZoomBackbone`` s, which make them."""
    return [m for m in detector.modules()
            if isinstance(m, GridBindingMixin)]


def _boxes_stay_uniform(preprocessor: Optional[ZoomDetDataPreprocessor]
                        ) -> bool:
    """Whether the detector's boxes stay in the uniform canvas (LZU,
    FOVEA's original-space training: ``box_space='uniform'``)."""
    return (preprocessor is not None and preprocessor.enabled
            and preprocessor.box_space == 'uniform')


def _zooms_features(preprocessor: Optional[ZoomDetDataPreprocessor]
                    ) -> bool:
    return (preprocessor is not None and preprocessor.enabled
            and preprocessor.zoom_on == 'features')


def _binds(preprocessor: Optional[ZoomDetDataPreprocessor]) -> bool:
    """Whether the detector's forwards bind something to its modules: the
    grids of LZU / FOVEA's head, the request of ZoomDet-rb, or (disabled)
    "not zoomed"."""
    return preprocessor is not None and (
        not preprocessor.enabled or _boxes_stay_uniform(preprocessor)
        or _zooms_features(preprocessor))


def _bindings(detector: nn.Module, inputs: Any, data_samples: Any,
              training: bool = False) -> Optional[List[Binding]]:
    """What the detector's ``LZUBackbone`` s get for one forward: one
    ``(inputs, grids)`` per batch (per branch of a multi-branch batch);
    ``[(None, None)]`` (features pass through) when the preprocessor is
    disabled; None when the samples are not given but the caller holds
    grids bound (``feature_grids``). With ``zoom_on='features'`` each
    binding carries the batch's ``FeatureZoomRequest`` (``training``: a
    ``'loss'`` forward, whose GT the backbone's grid moves).

    Raises:
        RuntimeError: naming the fix, when the detector has no
            ``LZUBackbone``, no samples are given, or a sample carries no
            ``zoom_feature_grid``.
    """
    preprocessor = zoom_preprocessor(detector)
    backbones = grid_bound_modules(detector)
    if preprocessor is not None and not preprocessor.enabled:
        return [(None, None)]  # the plain detector: nothing to unzoom
    if not backbones:
        raise RuntimeError(_NO_FEATURE_ZOOM if _zooms_features(preprocessor)
                           else _NO_LZU)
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
    bindings = []
    for name, samples in preprocessor.batch_branches(data_samples):
        x = inputs.get(name) if isinstance(inputs, dict) else inputs
        if _zooms_features(preprocessor):
            bindings.append((x, preprocessor.feature_zoom_request(
                samples, training)))
            continue
        samples = preprocessor.batch_samples(samples)
        missing = [i for i, s in enumerate(samples)
                   if 'zoom_feature_grid' not in s]
        if missing:
            where = '' if name is None else f' of branch {name!r}'
            raise RuntimeError(
                f'samples {missing}{where} carry no zoom_feature_grid: they '
                "did not pass through ZoomDetDataPreprocessor(box_space="
                "'uniform') (or their grid was released after a prediction:"
                ' run the preprocessor again)')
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
    if not _binds(preprocessor):
        yield  # nothing to bind (no zoom, or boxes zoomed with the image)
        return
    bindings = _bindings(detector, inputs, data_samples)
    backbones = grid_bound_modules(detector)
    for backbone in backbones:
        backbone.hold_grids(bindings)
    try:
        yield
    finally:
        for backbone in backbones:
            backbone.hold_grids(None)


def _unbind_feature_grids(detector: nn.Module) -> None:
    for backbone in grid_bound_modules(detector):
        backbone.unbind_grids()


def _feature_grid_pre_hook(detector: nn.Module, args: Tuple,
                           kwargs: Dict[str, Any]) -> None:
    """Bind the samples' grids (ZoomDet-rb: the request) to the
    LZUBackbones (FeatureZoomBackbones) for this forward."""
    preprocessor = zoom_preprocessor(detector)
    if not _binds(preprocessor):
        return None  # the image zoom with zoomed boxes: nothing to bind
    inputs = kwargs.get('inputs', args[0] if args else None)
    samples = kwargs.get('data_samples', args[1] if len(args) > 1 else None)
    mode = kwargs.get('mode', args[2] if len(args) > 2 else 'tensor')
    bindings = _bindings(detector, inputs, samples, training=mode == 'loss')
    if bindings is not None:
        for backbone in grid_bound_modules(detector):
            backbone.bind_grids(bindings)
    return None


def _box_warp_hook(detector: nn.Module, args: Tuple, kwargs: Dict[str, Any],
                   output: Any, keep_grid: bool = False) -> Any:
    preprocessor = zoom_preprocessor(detector)
    if _binds(preprocessor):
        _unbind_feature_grids(detector)
    if output is None:
        return None  # the forward (or a pre-hook) raised: always_call
    if preprocessor is None or not preprocessor.enabled:
        return None
    mode = kwargs.get('mode', args[2] if len(args) > 2 else 'tensor')
    if mode == 'loss':
        samples = kwargs.get('data_samples', args[1] if len(args) > 1 else
                             None)
        # the preprocessor unpacks its own batch format (a list, mmdet's
        # multi-branch dict, mmyolo's collated dict)
        output.update(preprocessor.loss_zoom(samples))
        return output
    if mode == 'predict':
        preprocessor.restore_predictions(output, keep_grid=keep_grid)
        return output
    return None  # 'tensor': raw head outputs, in canvas space by definition


def _check_two_stage_fovea(detector: nn.Module,
                           bound: List[GridBindingMixin]) -> None:
    """Both of a two-stage detector's heads map out of the zoom, or none:
    one alone trains the other against boxes of the wrong space."""
    rpn, roi = (getattr(detector, k, None) for k in ('rpn_head', 'roi_head'))
    if rpn is None or roi is None:
        return
    fovea = [m in bound for m in (rpn, roi)]
    if fovea[0] != fovea[1]:
        names = [type(m).__name__ for m in (rpn, roi)]
        one, other = (names[0], names[1]) if fovea[0] else (names[1],
                                                              names[0])
        raise RuntimeError(_HALF_FOVEA.format(one=one, other=f'a plain '
                                              f'{other}'))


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
    bound = grid_bound_modules(detector)
    rb = [m for m in bound if isinstance(m, FeatureZoomBackbone)]
    if _zooms_features(preprocessor) and (not rb or len(rb) != len(bound)):
        raise RuntimeError(_NO_FEATURE_ZOOM if not rb else (
            "ZoomDetDataPreprocessor(zoom_on='features') with an "
            'LZUBackbone or a FOVEA head: ZoomDet-rb zooms the boxes with '
            'the features; use one of them at a time'))
    if rb and preprocessor.enabled and not _zooms_features(preprocessor):
        raise RuntimeError(_STRAY_FEATURE_ZOOM)
    if _boxes_stay_uniform(preprocessor) and not bound:
        raise RuntimeError(_NO_LZU)
    if _boxes_stay_uniform(preprocessor):
        _check_two_stage_fovea(detector, bound)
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
