"""ZoomDet-rb (paper sec. 4.3, Table 7): the detector's own backbone
predicts the offsets, and the zoom acts on its features, not on pixels.

The preprocessor (``zoom_on='features'``) resizes each image uniformly onto
its canvas and leaves the GT in source pixels. This wrapper runs any
backbone on that canvas, reads offsets off one of its feature levels with
one zero-initialised convolution (``FeatureOffsets``, the network of an
``OffsetFieldGenerator``: the same fields as ZoomDet's), makes the batch's
``ZoomGrid`` from them and resamples every returned level onto the zoomed
canvas (``ZoomGrid.zoom_features``). It then hands the grid back to the
preprocessor (``FeatureZoomRequest.place``), which moves the GT onto the
canvas, keeps the zoom ratios for the zoom loss and gives each sample its
``zoom_grid``, exactly as after an image zoom: the neck and the heads train
and predict in zoomed space, and the ``BoxWarpHook`` maps the predictions
back.

The request is passed explicitly: the detector's forward pre-hook installed
by ``zoomdet_mm.attach`` / ``BoxWarpHook`` binds it for the duration of one
forward, and its forward hook unbinds it, also when the forward raises.
"""
import math
from dataclasses import replace
from typing import Optional, Sequence, Tuple, Union

import torch
import torch.nn as nn
import torch.nn.functional as F
from mmdet.registry import MODELS
from mmengine.model import BaseModule
from mmengine.registry import DefaultScope
from torch import Tensor

from ..data_preprocessors.zoomdet import zoom_random_stream
from ..utils.grid_binding import FeatureZoomRequest, GridBindingMixin
from ..zoom_generators import OffsetFieldGenerator
from .lzu import level_strides, wrap_plain_keys

NO_REQUEST = (
    'FeatureZoomBackbone (ZoomDet-rb) zooms its features by offsets it '
    'predicts itself, but nothing is bound for this forward: it needs '
    "ZoomDetDataPreprocessor(zoom_on='features') and the BoxWarpHook / "
    "zoomdet_mm.attach (custom_hooks = [dict(type='BoxWarpHook')] in the "
    'config, or zoomdet_mm.attach(model)), whose forward pre-hook hands it '
    "each batch's data samples while the detector runs; call the detector "
    'itself (model(inputs, data_samples, mode=...)), not extract_feat / '
    'predict / loss, or run those inside zoomdet_mm.engine.box_warp.'
    'feature_grids(model, inputs, data_samples).')


@MODELS.register_module()
class FeatureOffsets(BaseModule):
    """ZoomDet-rb's offset head: one convolution from a backbone level to
    the two offset channels ``(du, dv)`` (or the axis densities of the
    ``'separable'`` field), zero-initialised so that training starts at the
    uniform resize.

    ``out_stride`` is 1: one offset cell per feature cell (the generator's
    ``downsample`` is the level's stride).

    The convolution runs as ``conv_by_taps``: one matrix product of all
    its taps with the level, then the taps' shifted sums, because a
    convolution to two channels is a poor fit for oneDNN's CPU kernels
    (docs/notes/2026-12-17-zoomdet-rb-conv-by-taps.md).

    Args:
        in_channels: channels of the feature level it reads.
        kernel_size: odd; 3 costs ``18 in_channels + 2`` parameters
            (9,218 on a ResNet-50's C3).
    """

    out_stride = 1

    def __init__(self, in_channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        if in_channels < 1:
            raise ValueError('FeatureOffsets in_channels must be >= 1, got '
                             f'{in_channels}')
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError('FeatureOffsets kernel_size must be odd, got '
                             f'{kernel_size}')
        self.conv = nn.Conv2d(in_channels, 2, kernel_size,
                              padding=kernel_size // 2)
        self._zero()

    def _zero(self) -> None:
        nn.init.zeros_(self.conv.weight)
        nn.init.zeros_(self.conv.bias)

    def init_weights(self) -> None:
        """Zero, whatever a parent's ``init_cfg`` would do."""
        self._zero()

    def forward(self, x: Tensor) -> Tensor:
        """``(B, in_channels, h, w)`` -> ``(B, 2, h, w)``."""
        return conv_by_taps(x, self.conv.weight, self.conv.bias)


def conv_by_taps(x: Tensor, weight: Tensor, bias: Optional[Tensor]) -> Tensor:
    """``F.conv2d(x, weight, bias, padding=k // 2)`` for an odd ``k x k``
    kernel (stride 1, no dilation or groups), to float rounding.

    Each image's cells go through all ``k * k`` taps in one matrix product
    (``(k k O, C) @ (C, w)`` per row, on any view with unit column stride:
    no copy of ``x``); each tap's ``(O, h, w)`` response, zero-padded, is
    then summed at its shift. Cheap where ``O`` is small, as the offsets'
    two channels.
    """
    out_channels, _, k, k2 = weight.shape
    if k != k2 or k % 2 == 0:
        raise ValueError(f'conv_by_taps needs an odd square kernel, got '
                         f'{k} x {k2}')
    b, _, h, w = x.shape
    taps = weight.permute(2, 3, 0, 1).reshape(k * k * out_channels, -1)
    # (h, k k O, w) per image: the rows of one image are the matmul batch
    responses = torch.stack([torch.matmul(taps, image.transpose(0, 1))
                             for image in x])
    responses = responses.view(b, h, k * k, out_channels, w).permute(
        0, 2, 3, 1, 4)
    p = k // 2
    responses = F.pad(responses, (p, p, p, p))
    out = responses[:, 0, :, :h, :w]
    for dy in range(k):
        for dx in range(k):
            if dy or dx:
                out = out + responses[:, dy * k + dx, :, dy:dy + h,
                                      dx:dx + w]
    return out if bias is None else out + bias.view(1, -1, 1, 1)


@MODELS.register_module()
class FeatureZoomBackbone(GridBindingMixin, BaseModule):
    """Any backbone whose returned feature levels are zoomed by offsets
    read off one of them (ZoomDet-rb).

    Use::

        backbone=dict(type='FeatureZoomBackbone', in_channels=512,
                      offset_level=1, backbone=<the backbone's dict>)

    with ``data_preprocessor=dict(type='ZoomDetDataPreprocessor',
    zoom_on='features', ...)`` and the ``BoxWarpHook``.

    ``forward(x)`` runs the inner backbone on the uniform canvas batch; its
    level ``offset_level`` (stride ``s``) goes through ``FeatureOffsets``,
    one offset cell per feature cell spanning ``s`` canvas pixels of its
    image; ``OffsetFieldGenerator.make_grid`` turns them into the batch's
    grid, and every level is resampled by ``ZoomGrid.zoom_features`` at its
    stride. With the preprocessor's ``detection_grad`` the detection loss
    reaches the offsets through the sampling positions; the zoom loss
    reaches them through the GT's zoom ratios. Zero offsets (the initial
    convolution) give the inner backbone's features.

    The offset convolution is built on the zoom's own random stream
    (``zoom_random_stream``), so the neck and the heads built after it
    start as in the plain detector of the same seed.

    State dict: the inner backbone's keys sit under ``backbone.``; a plain
    detector's or a bare backbone's checkpoint loads all the same (its
    keys are moved under it; the offset convolution is then reported
    missing and stays zero).

    Args:
        backbone: config of the inner backbone.
        in_channels: channels of level ``offset_level``.
        offset_level: index, among the levels the backbone returns, of the
            one the offsets are read from (ResNet with ``out_indices=(0, 1,
            2, 3)``: 1 is C3, stride 8).
        kernel_size: of the offset convolution.
        field: ``'offsets'`` or ``'separable'`` (``OffsetFieldGenerator``).
        max_axis_zoom: the ``'separable'`` field's bound.
        offset_jitter: a random warp added in training (e.g.
            ``RandomOffsets``), or None.
        backbone_offset_grad: whether the gradients that reach the offsets
            (the zoom loss's, and with ``detection_grad`` the detection
            loss's through the sampling positions) go on into the backbone
            through the offset level. False (default) detaches that level's
            input to the convolution: the detection loss trains the
            backbone through the features alone, and the offsets' losses
            train the convolution only, because True lets the zoom loss
            reshape the detector's own features (docs/zoomdet-rb.md).
        strides: canvas pixels per cell of each returned level; ``None``:
            inferred from each forward (``infer_stride``).
        init_cfg: of the wrapper itself (leave it None and give the inner
            backbone its ``init_cfg``).
    """

    def __init__(self,
                 backbone: dict,
                 in_channels: int,
                 offset_level: int = 1,
                 kernel_size: int = 3,
                 field: str = 'offsets',
                 max_axis_zoom: float = 4.0,
                 offset_jitter: Optional[dict] = None,
                 backbone_offset_grad: bool = False,
                 strides: Optional[Sequence[float]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)
        if isinstance(backbone, dict) and backbone.get('type') in (
                'FeatureZoomBackbone', FeatureZoomBackbone, 'LZUBackbone'):
            raise ValueError('FeatureZoomBackbone wraps the original '
                             f"backbone, not a {backbone.get('type')}")
        if offset_level < 0:
            raise ValueError('FeatureZoomBackbone offset_level must be >= 0,'
                             f' got {offset_level}')
        if strides is not None:
            strides = tuple(float(s) for s in strides)
            if not strides or any(not s > 0 for s in strides):
                raise ValueError('FeatureZoomBackbone strides must be '
                                 f'positive, got {strides}')
        self.backbone = MODELS.build(backbone)
        # the offset head is mmdet's, whatever the caller's scope (mmyolo's
        # does not search mmdet's registry)
        with zoom_random_stream(), \
                DefaultScope.overwrite_default_scope('mmdet'):
            self.zoom_generator = OffsetFieldGenerator(
                offset_net=dict(type='FeatureOffsets',
                                in_channels=in_channels,
                                kernel_size=kernel_size),
                field=field, max_axis_zoom=max_axis_zoom,
                offset_jitter=offset_jitter)
        self.offset_level = int(offset_level)
        self.backbone_offset_grad = bool(backbone_offset_grad)
        self.strides: Optional[Tuple[float, ...]] = strides
        self.register_load_state_dict_pre_hook(wrap_plain_keys)

    # ------------------------------------------------------------------
    def forward(self, x: Tensor) -> Union[Tuple[Tensor, ...], Tensor]:
        request: Optional[FeatureZoomRequest] = self.bound_grids(
            x.shape[0], NO_REQUEST, inputs=x, name='FeatureZoomBackbone')
        feats = self.backbone(x)
        if request is None:  # a disabled preprocessor: the plain backbone
            return feats
        if not isinstance(request, FeatureZoomRequest):
            raise RuntimeError(
                'FeatureZoomBackbone was bound zoom grids, not a '
                "FeatureZoomRequest: its preprocessor must have zoom_on="
                "'features' (ZoomDet-rb makes the grid itself)")
        single = isinstance(feats, Tensor)
        levels = [feats] if single else list(feats)
        if self.offset_level >= len(levels):
            raise ValueError(
                f'FeatureZoomBackbone offset_level={self.offset_level}, but '
                f'its backbone returns {len(levels)} levels: pick one of '
                f'0..{len(levels) - 1} (and its in_channels)')
        strides = level_strides(self.strides, tuple(x.shape[-2:]), levels,
                                'FeatureZoomBackbone')
        stride = strides[self.offset_level]
        layout = replace(
            request.layout, downsample=stride,
            small_shapes=[(math.ceil(h / stride), math.ceil(w / stride))
                          for h, w in request.layout.canvas_shapes])
        offset_input = levels[self.offset_level]
        if not self.backbone_offset_grad:
            offset_input = offset_input.detach()
        grid = self.zoom_generator(offset_input, layout, request.samples,
                                   request.training)
        used = grid if request.training and request.detection_grad else \
            grid.detach()
        out = [used.zoom_features(f, s) for f, s in zip(levels, strides)]
        request.place(grid)
        if single:
            return out[0]
        return tuple(out) if isinstance(feats, tuple) else type(feats)(out)

__all__ = ['FeatureOffsets', 'FeatureZoomBackbone']
