"""LZU's backbone (Thavamani et al., CVPR 2023): zoom the image, unzoom the
features.

The preprocessor (``box_space='uniform'``) warps the image by the zoom grid
and leaves the boxes in the uniform resize's canvas; this wrapper runs any
backbone on the zoomed canvas and resamples each of its feature levels back
onto the uniform layout by the grid's exact inverse
(``ZoomGrid.unzoom_features``), so the neck and the heads work, train and
predict in uniform space.

The grids are passed explicitly: the detector's forward pre-hook installed
by ``zoomdet_mm.attach`` / ``BoxWarpHook`` binds each data sample's
``zoom_feature_grid`` to every ``LZUBackbone`` of the detector for the
duration of that forward (``bind_grids``), and its forward hook unbinds
them, also when the forward raises. An ``LZUBackbone`` run with nothing
bound raises.
"""
import math
from typing import List, Optional, Sequence, Tuple, Union

import torch
from mmdet.registry import MODELS
from mmengine.model import BaseModule
from torch import Tensor

from ...structures import ZoomGrid
from ..utils.grid_binding import GridBindingMixin

NO_GRIDS = (
    'LZUBackbone unzooms its features by each image\'s zoom grid, but no '
    'grids are bound for this forward: it needs '
    "ZoomDetDataPreprocessor(box_space='uniform') and the BoxWarpHook / "
    'zoomdet_mm.attach (custom_hooks = [dict(type=\'BoxWarpHook\')] in the '
    'config, or zoomdet_mm.attach(model)), whose forward pre-hook binds '
    "each data sample's zoom_feature_grid while the detector runs; call "
    'the detector itself (model(inputs, data_samples, mode=...)), not '
    'extract_feat / predict / loss, or run those inside '
    'zoomdet_mm.engine.box_warp.feature_grids(model, inputs, '
    'data_samples).')


@MODELS.register_module()
class LZUBackbone(GridBindingMixin, BaseModule):
    """Any backbone, run on the zoomed canvas, its features unzoomed.

    Use::

        backbone=dict(type='LZUBackbone', backbone=<the backbone's dict>)

    with ``data_preprocessor=dict(type='ZoomDetDataPreprocessor',
    box_space='uniform')`` and the ``BoxWarpHook``.

    ``forward(x)`` runs the inner backbone and resamples every level it
    returns (a tuple of ``(B, C, H_l, W_l)``, as mmdet backbones return;
    one tensor also works) with ``ZoomGrid.unzoom_features`` at that
    level's stride, image by image with that image's grid. The sampling
    positions carry no gradient; the features do, so the detection loss
    reaches the zoom through the warped image (``detection_grad=True``).

    ``init_weights`` and ``train()`` are the inner backbone's (mmdet's
    ResNet keeps ``norm_eval`` and ``frozen_stages``; its ``init_cfg``,
    e.g. torchvision's pretrained weights, loads as without the wrapper).

    State dict: the inner backbone's keys sit under ``backbone.`` of this
    module, so a detector's keys read ``backbone.backbone.*``. A checkpoint
    of the plain detector (``backbone.conv1.weight``, ...) or of the bare
    backbone loads all the same: a load pre-hook moves every key the inner
    backbone knows without the extra prefix under it (keys already
    prefixed are left alone; a key neither way is reported unexpected as
    usual).

    Args:
        backbone: config of the inner backbone.
        strides: canvas pixels per feature cell of each returned level,
            e.g. ``(4, 8, 16, 32)`` for a ResNet's four stages. ``None``:
            inferred from each forward, the input size over the level's
            size rounded to a power of two, the same on both axes (an
            error names this argument when it is not).
        step: the spacing (canvas pixels) of the lattice on which the
            grid's inverse is computed exactly (``unzoom_features``);
            bilinear in between.
        init_cfg: of the wrapper itself (it has no parameters of its own;
            leave it None and give the inner backbone its ``init_cfg``).
    """

    def __init__(self,
                 backbone: dict,
                 strides: Optional[Sequence[float]] = None,
                 step: float = 8.0,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)
        if isinstance(backbone, dict) and backbone.get('type') in (
                'LZUBackbone', LZUBackbone):
            raise ValueError('LZUBackbone wraps the original backbone, not '
                             'another LZUBackbone')
        if strides is not None:
            strides = tuple(float(s) for s in strides)
            if not strides or any(not s > 0 for s in strides):
                raise ValueError('LZUBackbone strides must be positive, got '
                                 f'{strides}')
        if not step > 0:
            raise ValueError(f'LZUBackbone step must be > 0, got {step}')
        self.backbone = MODELS.build(backbone)
        self.strides: Optional[Tuple[float, ...]] = strides
        self.step = float(step)
        self.register_load_state_dict_pre_hook(wrap_plain_keys)

    def _grids_for(self, x: Tensor) -> Optional[List[ZoomGrid]]:
        """The bound grids of the batch ``x`` (``GridBindingMixin``)."""
        return self.bound_grids(x.shape[0], NO_GRIDS, inputs=x,
                                name='LZUBackbone')

    # ------------------------------------------------------------------
    def forward(self, x: Tensor) -> Union[Tuple[Tensor, ...], Tensor]:
        grids = self._grids_for(x)
        feats = self.backbone(x)
        if grids is None:
            return feats
        single = isinstance(feats, Tensor)
        levels = [feats] if single else list(feats)
        strides = self.level_strides(tuple(x.shape[-2:]), levels)
        out = []
        for f, stride in zip(levels, strides):
            out.append(_cat([
                g.unzoom_features(f[i:i + 1], stride, step=self.step)
                for i, g in enumerate(grids)
            ]))
        if single:
            return out[0]
        return tuple(out) if isinstance(feats, tuple) else type(feats)(out)

    def level_strides(self, input_shape: Tuple[int, int],
                      levels: Sequence[Tensor]) -> List[float]:
        """Each level's stride: ``strides``, or inferred from the shapes."""
        return level_strides(self.strides, input_shape, levels,
                             'LZUBackbone')


def level_strides(strides: Optional[Sequence[float]],
                  input_shape: Tuple[int, int], levels: Sequence[Tensor],
                  name: str) -> List[float]:
    """The stride of each level a wrapped backbone returned: ``strides``
    (one per level), or, when None, ``infer_stride`` of each."""
    if strides is not None:
        if len(strides) != len(levels):
            raise ValueError(
                f'{name} has {len(strides)} strides {tuple(strides)} but '
                f'its backbone returned {len(levels)} feature levels: give '
                'one stride per returned level (out_indices)')
        return list(strides)
    return [infer_stride(input_shape, tuple(f.shape[-2:]), level, name)
            for level, f in enumerate(levels)]


def infer_stride(input_shape: Tuple[int, int], feature_shape: Tuple[int,
                                                                    int],
                 level: int = 0, name: str = 'LZUBackbone') -> float:
    """Canvas pixels per cell of a feature map: ``input / feature`` rounded
    to a power of two, the same on both axes, the feature size the input's
    over it rounded down or up (as strided convolutions give)."""
    strides = []
    for n, m in zip(input_shape, feature_shape):
        if m < 1:
            raise ValueError(f'{name}: feature level {level} is empty: '
                             f'{feature_shape}')
        strides.append(2.0**round(math.log2(n / m)))
    ok = strides[0] == strides[1] and all(
        math.floor(n / s) <= m <= math.ceil(n / s)
        for n, m, s in zip(input_shape, feature_shape, strides))
    if not ok:
        raise ValueError(
            f'{name} cannot infer the stride of feature level {level}: '
            f'input {input_shape}, features {feature_shape} (power-of-two '
            f'guesses {strides}); give the strides of the returned levels, '
            f'{name}(strides=[4, 8, 16, 32], ...)')
    return strides[0]


def _cat(tensors: List[Tensor]) -> Tensor:
    return tensors[0] if len(tensors) == 1 else torch.cat(tensors)


def wrap_plain_keys(module: BaseModule, state_dict: dict, prefix: str,
                     *args) -> None:
    """Load pre-hook: ``<prefix><key>`` -> ``<prefix>backbone.<key>`` for
    every key the inner backbone has (a checkpoint of the plain detector,
    or of the bare backbone loaded into this module)."""
    inner = prefix + 'backbone.'
    own = set(module.backbone.state_dict(keep_vars=True).keys())
    for key in [k for k in state_dict if k.startswith(prefix)]:
        rest = key[len(prefix):]
        wrapped = key.startswith(inner) and key[len(inner):] in own
        if not wrapped and rest in own and inner + rest not in state_dict:
            state_dict[inner + rest] = state_dict.pop(key)


__all__ = ['LZUBackbone', 'infer_stride', 'level_strides',
           'wrap_plain_keys']
