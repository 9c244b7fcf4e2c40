"""The forward hook that moves a detector's outputs out of the zoom.

mmengine calls ``after_val_iter`` only after ``evaluator.process`` and has
no hook point between a detector's losses and ``parse_losses``, so the
outputs are fixed by a PyTorch forward hook on the detector itself: it sees
the loss dict and the predictions before anyone else, through DDP and TTA
wrappers alike (ARCHITECTURE.md sec. 2).
"""
import functools
from typing import Any, Dict, List, Optional, Tuple

import torch.nn as nn
from torch.utils.hooks import RemovableHandle

from ..models import ZoomDetDataPreprocessor

_HANDLE = '_zoomdet_box_warp_handle'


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


def _box_warp_hook(detector: nn.Module, args: Tuple, kwargs: Dict[str, Any],
                   output: Any, keep_grid: bool = False) -> Any:
    preprocessor = zoom_preprocessor(detector)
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
    original-image coordinates. Idempotent: a second call returns the
    installed hook (re-installed, with this ``keep_grid``, if it differs).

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
    handle = getattr(detector, _HANDLE, None)
    installed = handle is not None and handle.id in detector._forward_hooks
    if installed and getattr(handle, 'keep_grid', False) != keep_grid:
        handle.remove()
        installed = False
    if not installed:
        handle = detector.register_forward_hook(
            functools.partial(_box_warp_hook, keep_grid=keep_grid),
            with_kwargs=True)
        handle.keep_grid = keep_grid
        setattr(detector, _HANDLE, handle)
    preprocessor.bind_hook(detector, handle.id)
    return handle


def detach(model: nn.Module) -> None:
    """Remove the hook installed by ``attach`` (a no-op without one)."""
    detector = unwrap_detector(model)
    handle = getattr(detector, _HANDLE, None)
    if handle is not None:
        handle.remove()
        setattr(detector, _HANDLE, None)
    preprocessor = zoom_preprocessor(detector)
    if preprocessor is not None:
        preprocessor.bind_hook(None)
