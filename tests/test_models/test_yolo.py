"""ZoomDet on mmyolo's YOLOv8 (``ZoomDetYOLOv5DataPreprocessor``).

mmyolo trains on ``yolov5_collate``'s dict (``bboxes_labels`` (N, 6)) and
tests on mmdet's samples with a letterbox (``pad_param``). With zero
offsets (a fresh OffsetNet's last convolution is zero) and the exact box
transform, the zoomed YOLOv8 must train and predict as the plain one;
``enabled=False`` must be mmyolo's ``YOLOv5DetDataPreprocessor``. The
shipped UAV configs build, train a step and test through mmengine's Runner.

A tiny YOLOv8: the shipped configs' YOLOv8-s with ``widen_factor`` 1/8
(channels 32 / 64 / 128), 128 x 128 pipelines, a 16-wide OffsetNet without
pretrained weights, on the tiny set of ``tiny_data``.
"""
import copy
import glob
import os.path as osp
import random

import numpy as np
import pytest
import torch
import torch.nn as nn

pytest.importorskip('mmyolo', reason='mmyolo is the optional yolo extra '
                    '(pip install -e .[yolo]); not installed')

from mmengine.config import Config, ConfigDict  # noqa: E402
from mmengine.logging import MessageHub  # noqa: E402
from mmengine.registry import DefaultScope, init_default_scope  # noqa: E402
from mmengine.runner import Runner  # noqa: E402
from mmengine.structures import InstanceData  # noqa: E402

import zoomdet_mm  # noqa: E402
from mmdet.registry import DATASETS  # noqa: E402
from mmdet.structures import DetDataSample  # noqa: E402
from mmyolo.registry import MODELS  # noqa: E402
from zoomdet_mm.models import ZoomDetYOLOv5DataPreprocessor  # noqa: E402
from zoomdet_mm.structures import ZoomFrame, ZoomGrid  # noqa: E402

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
UAV = {'visdrone': 'VisDroneDataset', 'uavdt': 'UAVDTDataset',
       'seadronessee': 'SeaDronesSeeDataset'}
NAME = 'configs/uav/{d}/yolov8_s_{v}_syncbn_fast_8xb16-500e_{d}.py'
YOLO_CONFIGS = [NAME.format(d=d, v=v) for d in UAV
                for v in ('uniform', 'zoomdet')]
ZOOM_CFG = NAME.format(d='visdrone', v='zoomdet')
SCALE = 128


@pytest.fixture(autouse=True)
def mmyolo_scope():
    """mmyolo's configs run under its default scope."""
    init_default_scope('mmyolo')
    yield
    init_default_scope('mmdet')


def load(path: str) -> Config:
    return Config.fromfile(osp.join(REPO, path))


def without_pretrained(cfg):
    if isinstance(cfg, dict):
        return ConfigDict({k: without_pretrained(v) for k, v in cfg.items()
                           if not (k == 'init_cfg' and isinstance(v, dict)
                                   and v.get('type') == 'Pretrained')})
    if isinstance(cfg, (list, tuple)):
        return type(cfg)(without_pretrained(v) for v in cfg)
    return cfg


def tiny_model(cfg: Config, num_classes: int, zoom: bool) -> ConfigDict:
    """The config's YOLOv8-s at 1/8 width (and a small OffsetNet without
    pretrained weights, exact box transform); ``zoom=False``: mmyolo's
    own preprocessor."""
    model = copy.deepcopy(cfg.model)
    for part in (model.backbone, model.neck, model.bbox_head.head_module):
        part.widen_factor = 0.125
    model.bbox_head.head_module.num_classes = num_classes
    model.train_cfg.assigner.num_classes = num_classes
    model.test_cfg.update(score_thr=0.0, nms_pre=200, max_per_img=50)
    pre = model.data_preprocessor
    if zoom:
        assert pre.type == 'mmdet.ZoomDetYOLOv5DataPreprocessor'
        pre.offset_net = dict(type='OffsetNet', base_channels=16)
        pre.box_transform = 'exact'
    else:
        model.data_preprocessor = dict(
            type='YOLOv5DetDataPreprocessor', mean=pre.mean, std=pre.std,
            bgr_to_rgb=pre.bgr_to_rgb)
    return model


def build(model_cfg: dict) -> nn.Module:
    torch.manual_seed(0)
    model = MODELS.build(model_cfg)
    model.init_weights()
    return model


def zoom_and_plain(cfg: Config, num_classes: int = 3):
    """The plain tiny YOLOv8 and its ZoomDet twin, same detector weights
    (the twin's OffsetNet keeps its fresh zero-offset weights), hooked."""
    plain = build(tiny_model(cfg, num_classes, zoom=False))
    zoom = build(tiny_model(cfg, num_classes, zoom=True))
    missing, unexpected = zoom.load_state_dict(plain.state_dict(),
                                               strict=False)
    assert not unexpected and all(
        k.startswith('data_preprocessor.zoom_generator.') for k in missing)
    zoomdet_mm.attach(zoom)
    return plain, zoom


def rescale(pipeline: list, scale: int = SCALE) -> list:
    """mmyolo's 640 x 640 pipelines at ``scale``."""
    pipeline = copy.deepcopy(pipeline)
    for step in pipeline:
        if 'img_scale' in step:
            step['img_scale'] = (scale, scale)
        if 'scale' in step:
            step['scale'] = (scale, scale)
        if step.get('border') is not None:
            step['border'] = (-scale // 2, -scale // 2)
    return pipeline


def tiny_loader(cfg: Config, data: dict, split: str,
                batch_size: int = 2) -> dict:
    loader = copy.deepcopy(cfg[f'{split}_dataloader'])
    loader.dataset.update(
        data_root=data['data_root'], ann_file=data['ann_file'],
        data_prefix=dict(img=data['img_prefix']),
        metainfo=dict(classes=data['classes']),
        pipeline=rescale(loader.dataset.pipeline))
    loader.update(batch_size=batch_size, num_workers=0,
                  persistent_workers=False, pin_memory=False)
    loader.sampler = dict(type='DefaultSampler', shuffle=False)
    return loader


def first_batch(cfg: Config, data: dict, split: str) -> dict:
    # Mosaic and the affine draw from numpy too (no worker seeds it here)
    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)
    loader = Runner.build_dataloader(tiny_loader(cfg, data, split), seed=0)
    return next(iter(loader))


@pytest.fixture(scope='module')
def zoom_cfg() -> Config:
    return load(ZOOM_CFG)


# ----------------------------------------------------------------------
# zero offsets = the plain YOLOv8
# ----------------------------------------------------------------------
def losses_and_grads(model: nn.Module, batch: dict):
    model.zero_grad(set_to_none=True)
    data = model.data_preprocessor(copy.deepcopy(batch), True)
    losses = model(**data, mode='loss')
    loss, _ = model.parse_losses(losses)
    loss.backward()
    grads = {n: p.grad.detach().clone() for n, p in model.named_parameters()
             if p.grad is not None and not n.startswith('data_preprocessor.')}
    return losses, grads, data


def test_zero_offsets_train_like_the_plain_yolov8(zoom_cfg, tiny_coco):
    """A Mosaic batch in yolov5_collate's dict: same canvas, same targets,
    every loss and detector gradient equal; the hook adds loss_zoom."""
    batch = first_batch(zoom_cfg, tiny_coco, 'train')
    assert set(batch['data_samples']) == {'bboxes_labels'}
    plain, zoom = zoom_and_plain(zoom_cfg)
    plain.train(), zoom.train()
    want, want_grads, want_data = losses_and_grads(plain, batch)
    got, got_grads, got_data = losses_and_grads(zoom, batch)
    torch.testing.assert_close(got_data['inputs'], want_data['inputs'],
                               rtol=0, atol=1e-5)
    torch.testing.assert_close(got_data['data_samples']['bboxes_labels'],
                               want_data['data_samples']['bboxes_labels'],
                               rtol=0, atol=1e-4)
    assert len(got_data['data_samples']['img_metas']) == 2
    assert set(want) == {'loss_cls', 'loss_bbox', 'loss_dfl'}
    assert set(got) == set(want) | {'loss_zoom', 'zoom_ratio',
                                     'zoom_unseen_boxes'}
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5, atol=1e-7)
    assert got['zoom_ratio'].item() == pytest.approx(1.0, abs=1e-4)
    assert got['zoom_unseen_boxes'].item() == 0
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        torch.testing.assert_close(got_grads[name], want_grads[name],
                                   rtol=1e-4, atol=1e-6, msg=name)
    # the zoom loss reaches the offset network
    conv = zoom.data_preprocessor.zoom_generator.offset_net.offset_conv
    assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0


def test_zero_offsets_predict_like_the_plain_yolov8(zoom_cfg, tiny_coco):
    """mmyolo's letterboxed test batch (pad_param, 96 x 128 images padded
    to 128 x 128): the same boxes in original pixels, scores, labels."""
    batch = first_batch(zoom_cfg, tiny_coco, 'test')
    pads = [s.pad_param.tolist() for s in batch['data_samples']]
    assert all(p[0] > 0 for p in pads), pads  # letterboxed top and bottom
    plain, zoom = zoom_and_plain(zoom_cfg)
    plain.eval(), zoom.eval()
    with torch.no_grad():
        want = plain.test_step(copy.deepcopy(batch))
        got = zoom.test_step(copy.deepcopy(batch))
    for g, w in zip(got, want):
        assert len(w.pred_instances) > 0
        torch.testing.assert_close(g.pred_instances.bboxes,
                                   w.pred_instances.bboxes, rtol=0,
                                   atol=1e-3)
        torch.testing.assert_close(g.pred_instances.scores,
                                   w.pred_instances.scores, rtol=0,
                                   atol=1e-5)
        assert torch.equal(g.pred_instances.labels, w.pred_instances.labels)
        assert tuple(g.ori_shape) == tuple(w.ori_shape) == (96, 128)
        assert g.scale_factor == w.scale_factor
        assert g.pad_param.tolist() == w.pad_param.tolist()
        assert 'zoom_grid' not in g  # released after the unwarp
        torch.testing.assert_close(g.zoom_gt_ratios['box'],
                                   torch.ones(len(g.gt_instances)))


def test_letterboxed_predictions_and_gt_ratios_under_a_real_zoom():
    """A non-uniform grid on a letterboxed source: a canvas box goes to the
    source by the grid, loses the padding and the scale; the GT zoom ratios
    are those at the GT's letterboxed position; the GT stays as it was."""
    src = (64, 64)
    ys, xs = torch.meshgrid(torch.linspace(-1, 1, 16),
                            torch.linspace(-1, 1, 16), indexing='ij')
    offsets = torch.stack([-0.3 * xs * torch.exp(-(xs**2 + ys**2)),
                           -0.3 * ys * torch.exp(-(xs**2 + ys**2))])[None]
    grid = ZoomGrid.from_offsets(offsets, src, src)
    pad = [8., 8., 0., 0.]  # top, bottom, left, right
    s = DetDataSample(metainfo=dict(
        zoom_grid=grid[0], img_shape=src, ori_shape=src,
        scale_factor=(1., 1.),
        zoom_source_meta=dict(img_shape=src, ori_shape=(24, 32),
                              scale_factor=(2.0, 2.0), pad_param=pad)))
    canvas_box = torch.tensor([[10., 20., 30., 40.]])
    s.pred_instances = InstanceData(bboxes=canvas_box.clone(),
                                    scores=torch.ones(1),
                                    labels=torch.zeros(1, dtype=torch.long))
    gt = torch.tensor([[4., 4., 12., 10.]])
    s.gt_instances = InstanceData(bboxes=gt.clone())
    ZoomDetYOLOv5DataPreprocessor.restore_predictions([s])
    source = grid.to_source([canvas_box])[0]
    want = (source - torch.tensor([0., 8., 0., 8.])) / 2.0
    want[:, 0::2] = want[:, 0::2].clamp(0, 32)
    want[:, 1::2] = want[:, 1::2].clamp(0, 24)
    torch.testing.assert_close(s.pred_instances.bboxes, want)
    assert torch.equal(s.gt_instances.bboxes, gt)
    frame = ZoomFrame((2.0, 2.0), grid=grid)
    ratios = frame.zoom_ratios(gt + torch.tensor([0., 4., 0., 4.]))
    torch.testing.assert_close(s.zoom_gt_ratios['box'], ratios['box'])
    assert not torch.allclose(ratios['box'], frame.zoom_ratios(gt)['box'])
    # the padding matters here
    assert s.pad_param == pad and tuple(s.ori_shape) == (24, 32)


# ----------------------------------------------------------------------
# the collated dict: disabled, batch augments, unseen boxes
# ----------------------------------------------------------------------
def yolo_batch() -> dict:
    torch.manual_seed(0)
    return dict(inputs=torch.randint(0, 256, (2, 3, 64, 96),
                                     dtype=torch.uint8),
                data_samples=dict(bboxes_labels=torch.tensor(
                    [[0, 1, 10., 12., 30., 40.], [0, 2, 40., 8., 60., 20.],
                     [1, 0, 2., 5., 12., 50.], [1, 2, 50., 30., 90., 60.]])))


YOLO_NORM = dict(mean=[0., 0., 0.], std=[255., 255., 255.], bgr_to_rgb=True)


def test_disabled_is_mmyolos_preprocessor():
    want = MODELS.build(dict(type='YOLOv5DetDataPreprocessor', **YOLO_NORM))
    got = MODELS.build(dict(type='mmdet.ZoomDetYOLOv5DataPreprocessor',
                            enabled=False, **YOLO_NORM))
    assert got.zoom_generator is None and not list(got.parameters())
    w, g = want(yolo_batch(), True), got(yolo_batch(), True)
    assert torch.equal(g['inputs'], w['inputs'])
    assert torch.equal(g['data_samples']['bboxes_labels'],
                       w['data_samples']['bboxes_labels'])
    assert g['data_samples']['img_metas'] == w['data_samples']['img_metas']


def test_mmyolo_batch_augments_run_on_the_zoomed_dict():
    """mmyolo's YOLOXBatchSyncRandomResize, named as in mmyolo's configs
    (its scope), beside the zoom's modules (mmdet's): at zero offsets the
    zoomed batch resizes as mmyolo's own preprocessor resizes it."""
    augments = [dict(type='YOLOXBatchSyncRandomResize',
                     random_size_range=(96, 160), size_divisor=32,
                     interval=1)]
    want = MODELS.build(dict(type='YOLOv5DetDataPreprocessor',
                             batch_augments=augments, **YOLO_NORM))
    got = MODELS.build(dict(type='mmdet.ZoomDetYOLOv5DataPreprocessor',
                            batch_augments=augments, box_transform='exact',
                            **YOLO_NORM)).eval()
    assert type(got.batch_augments[0]).__name__ == \
        'YOLOXBatchSyncRandomResize'
    holder = nn.Module()
    holder.data_preprocessor = got
    zoomdet_mm.attach(holder)
    MessageHub.get_current_instance().update_info('iter', 0)
    for _ in range(2):  # the second call resizes to the size drawn first
        random.seed(1)
        w = want(yolo_batch(), True)
        random.seed(1)
        g = got(yolo_batch(), True)
    assert w['inputs'].shape[-2:] != (64, 96)
    torch.testing.assert_close(g['inputs'], w['inputs'], rtol=0, atol=1e-4)
    torch.testing.assert_close(g['data_samples']['bboxes_labels'],
                               w['data_samples']['bboxes_labels'])
    assert [m['batch_input_shape'] for m in g['data_samples']['img_metas']
            ] == [tuple(w['inputs'].shape[-2:])] * 2


class ConstantOffsets(nn.Module):
    """A constant offset field ``(du, 0)``: du = 0.5 shifts every sample
    right by a quarter of the width, so the left quarter is never seen."""

    def __init__(self, du: float) -> None:
        super().__init__()
        self.du = du

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, _, h, w = images.shape
        out = images.new_zeros(b, 2, h, w)
        out[:, 0] = self.du
        return out


def test_unseen_boxes_leave_the_targets_and_are_counted():
    """mmyolo's dict has no ignored boxes: a GT box the canvas does not show
    is not a target, is counted in zoom_unseen_boxes, and the zoom loss
    still sees it."""
    pre = MODELS.build(dict(type='mmdet.ZoomDetYOLOv5DataPreprocessor',
                            box_transform='exact', **YOLO_NORM)).eval()
    pre.zoom_generator.offset_net = ConstantOffsets(0.5)
    holder = nn.Module()
    holder.data_preprocessor = pre
    zoomdet_mm.attach(holder)
    out = pre(yolo_batch(), True)['data_samples']
    # image 1's first box (x 2-12 of 96) lies in the unseen left quarter
    kept = out['bboxes_labels']
    assert kept[:, :2].tolist() == [[0, 1], [0, 2], [1, 2]]
    metas = out['img_metas']
    assert [m['zoom_unseen'] for m in metas] == [0, 1]
    assert [len(m['zoom_ratios'].ratios) for m in metas] == [2, 2]
    logged = pre.loss_zoom(out)
    assert logged['zoom_unseen_boxes'].item() == 1.0
    assert torch.isfinite(logged['loss_zoom'])
    # the kept boxes are what the grid makes of them
    grid = metas[1]['zoom_grid']
    want = grid.to_zoomed([torch.tensor([[50., 30., 90., 60.]])],
                          mode='exact')[0]
    torch.testing.assert_close(kept[2:, 2:], want)


# ----------------------------------------------------------------------
# ZoomDet-rb (FeatureZoomBackbone) on mmyolo's dict
# ----------------------------------------------------------------------
def tiny_rb_model(cfg: Config, num_classes: int = 3) -> ConfigDict:
    """The tiny YOLOv8 with ZoomDet-rb: the image resized uniformly, and its
    CSPDarknet wrapped in FeatureZoomBackbone reading the offsets off its
    stride-8 level (32 channels at 1/8 width)."""
    model = tiny_model(cfg, num_classes, zoom=True)
    model.data_preprocessor.update(zoom_on='features', offset_net=None)
    inner = dict(model.backbone, type='mmyolo.' + model.backbone.type)
    model.backbone = dict(type='mmdet.FeatureZoomBackbone', in_channels=32,
                          offset_level=0, backbone=inner)
    return model


def rb_and_plain(cfg: Config):
    plain = build(tiny_model(cfg, 3, zoom=False))
    rb = build(tiny_rb_model(cfg))
    missing, unexpected = rb.load_state_dict(plain.state_dict(),
                                             strict=False)
    assert not unexpected and all(
        k.startswith('backbone.zoom_generator.') for k in missing)
    zoomdet_mm.attach(rb)
    return plain, rb


def test_zoomdet_rb_at_zero_offsets_trains_like_the_plain_yolov8(
        zoom_cfg, tiny_coco):
    """ZoomDet-rb on the collated dict: the GT the head gets and every
    loss and detector gradient are the plain YOLOv8's; the zoom loss comes
    back through the dict's img_metas and reaches the offset convolution."""
    batch = first_batch(zoom_cfg, tiny_coco, 'train')
    plain, rb = rb_and_plain(zoom_cfg)
    plain.train(), rb.train()
    want, want_grads, want_data = losses_and_grads(plain, batch)
    got, got_grads, got_data = losses_and_grads(rb, batch)
    torch.testing.assert_close(got_data['data_samples']['bboxes_labels'],
                               want_data['data_samples']['bboxes_labels'],
                               rtol=0, atol=1e-4)
    assert set(got) == set(want) | {'loss_zoom', 'zoom_ratio',
                                     'zoom_unseen_boxes'}
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5, atol=1e-7)
    assert got['zoom_ratio'].item() == pytest.approx(1.0, abs=1e-4)
    renamed = {k.replace('backbone.backbone.', 'backbone.'): v
               for k, v in got_grads.items()
               if not k.startswith('backbone.zoom_generator.')}
    assert renamed.keys() == want_grads.keys()
    for name in want_grads:
        torch.testing.assert_close(renamed[name], want_grads[name],
                                   rtol=1e-4, atol=1e-6, msg=name)
    conv = rb.backbone.zoom_generator.offset_net.conv
    assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0


def test_zoomdet_rb_moves_the_dicts_gt_with_its_grid(zoom_cfg, tiny_coco):
    """A constant shift from the offset convolution: the bboxes_labels the
    head reads are the source GT moved by each image's grid (the same dict,
    updated in place after the backbone made the grid)."""
    batch = first_batch(zoom_cfg, tiny_coco, 'train')
    _, rb = rb_and_plain(zoom_cfg)
    rb.train()
    with torch.no_grad():
        rb.backbone.zoom_generator.offset_net.conv.bias[0] = 0.05
    data = rb.data_preprocessor(copy.deepcopy(batch), True)
    source = data['data_samples']['bboxes_labels'].clone()
    rb(**data, mode='loss')
    moved = data['data_samples']['bboxes_labels']
    metas = data['data_samples']['img_metas']
    assert [m['zoom_unseen'] for m in metas] == [0] * len(metas)
    assert torch.equal(moved[:, :2], source[:, :2])
    assert not torch.allclose(moved[:, 2:], source[:, 2:], atol=1.0)
    for i, meta in enumerate(metas):
        rows = source[:, 0] == i
        want = meta['zoom_grid'].to_zoomed([source[rows, 2:]],
                                           mode='exact')[0]
        torch.testing.assert_close(moved[rows, 2:], want.to(moved))


def test_zoomdet_rb_refuses_mmyolo_batch_augments():
    with pytest.raises(ValueError, match='batch_augments=None'):
        MODELS.build(dict(
            type='mmdet.ZoomDetYOLOv5DataPreprocessor', zoom_on='features',
            batch_augments=[dict(type='YOLOXBatchSyncRandomResize',
                                 random_size_range=(64, 96),
                                 size_divisor=32, interval=1)],
            **YOLO_NORM))


def test_masks_in_the_dict_are_refused_while_zooming():
    pre = MODELS.build(dict(type='mmdet.ZoomDetYOLOv5DataPreprocessor',
                            **YOLO_NORM)).eval()
    holder = nn.Module()
    holder.data_preprocessor = pre
    zoomdet_mm.attach(holder)
    batch = yolo_batch()
    batch['data_samples']['masks'] = torch.zeros(4, 64, 96)
    with pytest.raises(NotImplementedError, match='masks'):
        pre(batch, True)


# ----------------------------------------------------------------------
# the shipped configs
# ----------------------------------------------------------------------
def test_every_yolo_config_exists():
    found = sorted(osp.relpath(p, REPO) for p in glob.glob(
        osp.join(REPO, 'configs', '**', 'yolov8_*.py'), recursive=True)
        if '_base_' not in p)
    assert found == sorted(YOLO_CONFIGS)


@pytest.mark.parametrize('path', YOLO_CONFIGS)
def test_yolo_config_builds_for_its_uav_dataset(path):
    """Its model builds under mmyolo's scope; its data (root, files,
    classes) and evaluators are those of the dataset's mmdet configs."""
    cfg = load(path)
    dataset = osp.basename(osp.dirname(path))
    twin = load(f'configs/uav/{dataset}/'
                f'retinanet_r50_fpn_uniform_4xb2-24e_{dataset}.py')
    assert cfg.default_scope == 'mmyolo'
    assert 'zoomdet_mm' in cfg.custom_imports.imports
    classes = DATASETS.get(UAV[dataset]).METAINFO['classes']
    for split in ('train', 'val', 'test'):
        ours, theirs = cfg[f'{split}_dataloader'].dataset, twin[
            f'{split}_dataloader'].dataset
        assert ours.type == 'YOLOv5CocoDataset'  # Mosaic needs its dataset
        assert ours.metainfo.classes == classes
        for key in ('data_root', 'ann_file', 'data_prefix'):
            assert ours[key] == theirs[key], (split, key)
    train = [t.type for t in cfg.train_dataloader.dataset.pipeline]
    assert 'Mosaic' in train and 'mmdet.Albu' not in train
    switch = cfg.custom_hooks[1]
    assert switch.type == 'mmdet.PipelineSwitchHook'
    assert 'mmdet.Albu' not in [t.type for t in switch.switch_pipeline]
    zooms = '_zoomdet_' in path
    for evaluator, theirs in ((cfg.val_evaluator, twin.val_evaluator),
                              (cfg.test_evaluator, twin.test_evaluator)):
        assert [(e.type, e.ann_file) for e in evaluator[:2]] == [
            ('mmdet.' + e.type, e.ann_file) for e in theirs]
        assert [e.type for e in evaluator[2:]] == (
            ['mmdet.ZoomRatioMetric'] if zooms else [])
    assert cfg.model.test_cfg.max_per_img == 500
    hooks = [h.type for h in cfg.custom_hooks]
    assert hooks == ['EMAHook', 'mmdet.PipelineSwitchHook'] + (
        ['mmdet.BoxWarpHook'] if zooms else [])
    model = MODELS.build(without_pretrained(cfg.model))
    assert model.bbox_head.num_classes == len(classes)
    assert type(model.data_preprocessor).__name__ == (
        'ZoomDetYOLOv5DataPreprocessor' if zooms
        else 'YOLOv5DetDataPreprocessor')


@pytest.mark.parametrize('path', [c for c in YOLO_CONFIGS
                                  if '_zoomdet_' in c])
def test_yolo_zoomdet_config_is_its_uniform_twin_plus_the_zoom(path):
    cfg, uniform = load(path), load(path.replace('_zoomdet_', '_uniform_'))
    pre, plain = cfg.model.data_preprocessor, uniform.model.data_preprocessor
    assert pre.type == 'mmdet.ZoomDetYOLOv5DataPreprocessor'
    assert {k: pre[k] for k in plain if k != 'type'} == {
        k: v for k, v in plain.items() if k != 'type'}  # mean, std, bgr
    # ../_base_/zoomdet.py's paper zoom: the released loss, ImageNet trunk
    zoomdet = load('configs/uav/_base_/zoomdet.py'
                   ).zoomdet_paper_preprocessor
    assert pre.zoom_loss == zoomdet.zoom_loss
    assert pre.offset_net == zoomdet.offset_net
    model, twin = dict(cfg.model), dict(uniform.model)
    model.pop('data_preprocessor'), twin.pop('data_preprocessor')
    assert model == twin
    assert cfg.custom_hooks[:-1] == uniform.custom_hooks
    for key in ('train_dataloader', 'val_dataloader', 'optim_wrapper',
                'train_cfg', 'default_hooks'):
        assert cfg[key] == uniform[key], key


def test_zoomdet_config_trains_and_tests_through_the_runner(
        zoom_cfg, tiny_coco, tmp_path):
    """The shipped VisDrone ZoomDet config (its hooks: EMA, pipeline
    switch, BoxWarpHook; its evaluators), shrunk: one training epoch of two
    Mosaic batches logs loss_zoom, and the test loop scores predictions in
    original pixels."""
    cfg = copy.deepcopy(zoom_cfg)
    cfg.model = tiny_model(cfg, len(tiny_coco['classes']), zoom=True)
    cfg.work_dir = str(tmp_path)
    for split in ('train', 'test'):
        cfg[f'{split}_dataloader'] = tiny_loader(cfg, tiny_coco, split)
    ann = osp.join(tiny_coco['data_root'], tiny_coco['ann_file'])
    for metric in cfg.test_evaluator[:2]:
        metric.ann_file = ann
    cfg.train_cfg.update(max_epochs=1, val_interval=2)
    cfg.val_cfg = cfg.val_dataloader = cfg.val_evaluator = None  # test only
    cfg.default_hooks.logger.interval = 1
    cfg.default_hooks.checkpoint = dict(type='CheckpointHook', interval=2)
    cfg.env_cfg.dist_cfg = dict(backend='gloo')
    cfg.load_from = None
    # mmengine yapf-formats a parsed config's text a few times per runner
    # (~0.7 s each); the plain text is just as valid
    runner = Runner.from_cfg(Config(cfg.to_dict(), format_python_code=False))
    runner.train()
    logged = runner.message_hub.log_scalars
    assert 'train/loss_zoom' in logged and 'train/zoom_ratio' in logged
    assert 'train/zoom_unseen_boxes' in logged
    metrics = runner.test()
    assert 'coco/bbox_mAP' in metrics
    assert any(k.startswith('zoom/') for k in metrics), metrics


def test_nested_modules_are_mmdets_whatever_the_scope():
    """mmyolo's registries are children of mmengine's root, not of
    mmdet's: under default_scope='mmyolo' the zoom's own modules are still
    found (the preprocessor builds them in mmdet's scope)."""
    assert DefaultScope.get_current_instance().scope_name == 'mmyolo'
    import mmyolo.registry
    assert mmyolo.registry.MODELS.parent.scope == 'mmengine'
    pre = MODELS.build(dict(type='mmdet.ZoomDetYOLOv5DataPreprocessor',
                            zoom_loss=dict(type='ZoomLoss',
                                           preset='authors')))
    assert type(pre.zoom_generator).__name__ == 'OffsetFieldGenerator'
    assert pre.zoom_loss.preset == 'authors'
    assert DefaultScope.get_current_instance().scope_name == 'mmyolo'
