"""The uniform twin of a zoom config, and what its cost is measured on.

A zoom detector's *uniform twin* is the same detector with the plain
``DetDataPreprocessor`` and the backbone unwrapped: the cost of the zoom is
the difference between the two, built with the same weights where they
share them. ``tools/analysis/zoom_cost.py`` and ``tools/gpu_check.py``
time them on :func:`make_batch` (one synthetic frame, uint8 CHW as a
dataloader gives it) with :func:`train_step_fn` and :func:`overhead_fns`.
"""
import copy
from typing import Callable, Dict, List, Sequence, Tuple

import torch
import torch.nn as nn
from mmengine.config import Config, ConfigDict
from mmengine.structures import InstanceData

from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.utils import register_all_modules

from ..engine import attach
from ..engine.box_warp import feature_grids

#: The ``ZoomDetDataPreprocessor`` arguments its parent does not take.
ZOOM_PREPROCESSOR_KEYS = (
    'zoom_generator', 'offset_net', 'field', 'max_axis_zoom',
    'offset_jitter', 'box_space', 'zoom_on', 'zoom_loss', 'downsample',
    'offset_input', 'box_transform', 'detection_grad', 'enabled')
WRAPPING_BACKBONES = ('LZUBackbone', 'FeatureZoomBackbone')


def uniform_model_cfg(model_cfg: ConfigDict) -> ConfigDict:
    """The uniform detector of a zoom config's ``model``: the plain
    preprocessor, the backbone unwrapped, its ``init_cfg`` dropped (no
    downloads)."""
    uniform_cfg = copy.deepcopy(model_cfg)
    pre = uniform_cfg.data_preprocessor
    for key in ZOOM_PREPROCESSOR_KEYS:
        pre.pop(key, None)
    pre.type = 'DetDataPreprocessor'
    if uniform_cfg.backbone.type in WRAPPING_BACKBONES:
        uniform_cfg.backbone = uniform_cfg.backbone.backbone
    uniform_cfg.backbone.pop('init_cfg', None)  # no downloads
    return uniform_cfg


def build_models(cfgs: Sequence[Config]) -> Tuple[nn.Module, List[nn.Module]]:
    """(uniform, [zoom detectors]), in eval mode, the zoom detectors
    attached; the uniform one (of the first config) shares every weight of
    each zoom twin but its zoom's own. Weights are PyTorch's initial ones
    (seed 0), nothing is downloaded.

    Raises:
        ValueError: a config without ``ZoomDetDataPreprocessor``, or configs
            whose uniform twins differ.
    """
    register_all_modules()
    uniform_cfg = uniform_model_cfg(cfgs[0].model)
    zooms = []
    for cfg in cfgs:
        if cfg.model.data_preprocessor.type != 'ZoomDetDataPreprocessor':
            raise ValueError('give ZoomDet configs (data_preprocessor type '
                             'ZoomDetDataPreprocessor)')
        if uniform_model_cfg(cfg.model) != uniform_cfg:
            raise ValueError('the configs must zoom the same detector: '
                             'their uniform twins differ')
        zoom_cfg = copy.deepcopy(cfg.model)
        inner = zoom_cfg.backbone
        if inner.type in WRAPPING_BACKBONES:
            inner = inner.backbone
        inner.pop('init_cfg', None)
        torch.manual_seed(0)
        zooms.append(MODELS.build(zoom_cfg))
    torch.manual_seed(0)
    uniform = MODELS.build(uniform_cfg)
    for zoom in zooms:
        # uniform -> zoom: the wrappers' load hooks map the plain
        # backbone's keys (the other way would skip them)
        zoom.load_state_dict(uniform.state_dict(), strict=False)
        attach(zoom)
        zoom.eval()
    return uniform.eval(), zooms


def build_pair(cfg: Config) -> Tuple[nn.Module, nn.Module]:
    """(uniform, zoomdet) detectors; the uniform one shares every weight."""
    uniform, (zoom, ) = build_models([cfg])
    return uniform, zoom


def make_batch(shape: Tuple[int, int], n_boxes: int = 20,
               seed: int = 0) -> dict:
    """One image of ``shape`` (h, w) with small GT boxes, as a dataloader
    would give it (uint8 CHW, a DetDataSample with metainfo)."""
    gen = torch.Generator().manual_seed(seed)
    h, w = shape
    image = torch.randint(0, 256, (3, h, w), generator=gen,
                          dtype=torch.uint8)
    xy = torch.rand(n_boxes, 2, generator=gen) * torch.tensor([w - 40, h - 40])
    wh = 6 + torch.rand(n_boxes, 2, generator=gen) * 26
    sample = DetDataSample(metainfo=dict(
        img_shape=(h, w), ori_shape=(h, w), pad_shape=(h, w),
        scale_factor=(1.0, 1.0), img_id=0))
    sample.gt_instances = InstanceData(
        bboxes=torch.cat([xy, xy + wh], 1),
        labels=torch.zeros(n_boxes, dtype=torch.long))
    return dict(inputs=[image], data_samples=[sample])


def train_step_fn(model: nn.Module, batch: dict) -> Callable[[], None]:
    """One SGD step (lr 0: the weights stay) on a copy of ``batch``, the
    model left in eval mode."""
    params = [p for p in model.parameters() if p.requires_grad]
    optim = torch.optim.SGD(params, lr=0.0)

    def step() -> None:
        model.train()
        data = model.data_preprocessor(copy.deepcopy(batch), True)
        loss, _ = model.parse_losses(model(**data, mode='loss'))
        optim.zero_grad()
        loss.backward()
        optim.step()
        model.eval()

    return step


def wraps_backbone(model: nn.Module) -> bool:
    return type(model.backbone).__name__ in WRAPPING_BACKBONES


def overhead_fns(name: str, model: nn.Module,
                 batch: dict) -> Dict[str, Callable[[], object]]:
    """The parts of a test forward that a zoom changes, to time alone:
    ``<name>/pre``, the preprocessing; for a wrapped backbone (ZoomDet-rb,
    LZU) also ``<name>/wrapped``, the wrapper on the same preprocessed
    batch with its inner backbone answering from a cache of its features:
    the wrapper's own work alone (the difference of the wrapper's and the
    backbone's timings would carry a second or two of noise each)."""
    fns: Dict[str, Callable[[], object]] = {
        f'{name}/pre': lambda: model.data_preprocessor(
            copy.deepcopy(batch), False)}
    if wraps_backbone(model):
        data = model.data_preprocessor(copy.deepcopy(batch), False)
        inner = model.backbone.backbone
        with torch.no_grad():
            feats = inner(data['inputs'])

        def wrapped() -> None:
            inner.forward = lambda *args, **kwargs: feats
            try:
                with feature_grids(model, data['inputs'],
                                   copy.deepcopy(data['data_samples'])):
                    model.backbone(data['inputs'])
            finally:
                del inner.forward

        fns[f'{name}/wrapped'] = wrapped
    return fns


def overhead_seconds(times: Dict[str, float], name: str) -> float:
    """A row's timed overhead from ``overhead_fns``' medians."""
    return times[f'{name}/pre'] + times.get(f'{name}/wrapped', 0.0)


__all__ = [
    'ZOOM_PREPROCESSOR_KEYS', 'uniform_model_cfg', 'build_models',
    'build_pair', 'make_batch', 'train_step_fn', 'wraps_backbone',
    'overhead_fns', 'overhead_seconds'
]
