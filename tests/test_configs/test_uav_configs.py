"""Every config under configs/ parses and builds its detector for its
dataset; the UAV configs follow the paper's setup (sec. 4.1) and their data
root moves the way configs/uav/README.md says."""
import argparse
import functools
import glob
import os
import os.path as osp
from typing import Any, List

import pytest
from mmengine.config import Config, ConfigDict, DictAction

import zoomdet_mm  # noqa: F401  (registers the datasets and models)
from mmdet.registry import DATASETS, MODELS
from mmdet.utils import register_all_modules

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
#: mmyolo's YOLOv8 configs (configs/uav/*/yolov8_s_*) build under
#: default_scope='mmyolo' with the optional mmyolo installed, and follow
#: mmyolo's recipe, not the paper's schedule: tests/test_models/test_yolo.py
#: checks their data, evaluators, hooks and zoom against their mmdet twins.
CONFIGS = sorted(
    osp.relpath(path, REPO)
    for path in glob.glob(osp.join(REPO, 'configs', '**', '*.py'),
                          recursive=True)
    if '_base_' not in osp.relpath(path, REPO).split(os.sep)
    and not osp.basename(path).startswith('yolov8_'))
#: config folder -> (dataset type, number of classes)
DATASET_OF_FOLDER = {
    'zoomdet': ('CocoDataset', 80),
    'visdrone': ('VisDroneDataset', 10),
    'uavdt': ('UAVDTDataset', 3),
    'seadronessee': ('SeaDronesSeeDataset', 5),
    'synthetic': ('SyntheticDroneDataset', 3),
    'argoverse': ('ArgoverseHDDataset', 8),
    'dior': ('DIORDataset', 20),
}
UAV_DATASETS = ('visdrone', 'uavdt', 'seadronessee')
DETECTORS = ('faster-rcnn_r50_fpn', 'retinanet_r50_fpn')
VARIANTS = ('uniform', 'zoomdet', 'zoomdet-paper', 'zoomdet-hires',
            'zoomdet-rb', 'saliency', 'fovea', 'lzu')
UAV_CONFIGS = [
    f'configs/uav/{dataset}/{detector}_{variant}_4xb2-24e_{dataset}.py'
    for dataset in UAV_DATASETS for detector in DETECTORS
    for variant in VARIANTS
]
CANVAS = (1333, 800)


@functools.lru_cache(maxsize=None)
def load(path: str) -> Config:
    """The parsed config (cached: do not modify it)."""
    return Config.fromfile(osp.join(REPO, path))


def without_pretrained(cfg: Any) -> Any:
    """A copy of a config tree without ``Pretrained`` init_cfg entries."""
    if isinstance(cfg, dict):
        return ConfigDict({
            k: without_pretrained(v) for k, v in cfg.items()
            if not (k == 'init_cfg' and isinstance(v, dict)
                    and v.get('type') == 'Pretrained')})
    if isinstance(cfg, (list, tuple)):
        return type(cfg)(without_pretrained(v) for v in cfg)
    return cfg


def class_heads(model) -> List:
    """The heads that classify into the dataset's classes (not the RPN)."""
    return [model.roi_head.bbox_head] if hasattr(model, 'roi_head') else [
        model.bbox_head]


#: name parts of the configs that zoom (ZoomDet, the control, the other
#: generators)
ZOOMING = ('_zoomdet', '_random-warp', '_saliency', '_fovea', '_lzu')


def is_zoomdet(path: str) -> bool:
    """Whether the config zooms: ZoomDet's, the random-warp control's, or
    another zoom generator's."""
    return any(part in osp.basename(path) for part in ZOOMING)


def moves_boxes(path: str) -> bool:
    """Whether its boxes move with the zoom (all zooms but LZU's), so that
    it reports zoom ratios."""
    return is_zoomdet(path) and '_lzu' not in osp.basename(path)


def test_every_uav_config_exists():
    assert set(UAV_CONFIGS) <= set(CONFIGS)
    assert len([c for c in CONFIGS if c.startswith('configs/uav/')]) == len(
        UAV_CONFIGS)


@pytest.mark.parametrize('path', CONFIGS)
def test_config_builds_its_detector_for_its_dataset(path):
    cfg = load(path)
    dataset_type, num_classes = DATASET_OF_FOLDER[osp.basename(
        osp.dirname(path))]
    for split in ('train', 'val', 'test'):
        assert cfg[f'{split}_dataloader'].dataset.type == dataset_type
    classes = DATASETS.get(dataset_type).METAINFO['classes']
    assert len(classes) == num_classes

    register_all_modules()
    model = MODELS.build(without_pretrained(cfg.model))
    if type(model).__name__ == 'TwoPassZoomDetector':  # FOVEA's test mode
        model = model.module
    assert [h.num_classes for h in class_heads(model)] == [num_classes]
    hooks = [h['type'] for h in cfg.get('custom_hooks', [])]
    preprocessor = type(model.data_preprocessor).__name__
    if is_zoomdet(path):
        assert preprocessor == 'ZoomDetDataPreprocessor'
        assert hooks == ['BoxWarpHook']
    else:
        assert preprocessor == 'DetDataPreprocessor'
        assert 'BoxWarpHook' not in hooks
    if is_zoomdet(path) or dataset_type != 'CocoDataset':
        assert 'zoomdet_mm' in cfg.custom_imports.imports


@pytest.mark.parametrize('path', UAV_CONFIGS)
def test_uav_config_follows_the_paper_setup(path):
    cfg = load(path)
    assert cfg.train_cfg.max_epochs == 24
    optimizer = cfg.optim_wrapper.optimizer
    assert (optimizer.type, optimizer.lr, optimizer.momentum,
            optimizer.weight_decay) == ('SGD', 0.01, 0.9, 1e-4)
    steps = [s for s in cfg.param_scheduler if s.type == 'MultiStepLR']
    assert [(s.milestones, s.gamma, s.by_epoch) for s in steps] == [
        ([16, 22], 0.1, True)]
    # 4 GPUs x 2 images: the batch lr 0.01 is for (mmdet's linear rule,
    # the authors' configs), and what the 4xb2 in the name says
    assert cfg.train_dataloader.batch_size == 2 and '_4xb2-' in path
    assert cfg.auto_scale_lr == dict(enable=False, base_batch_size=8)

    hires = 'zoomdet-hires' in path
    for split in ('train', 'val', 'test'):
        pipeline = cfg[f'{split}_dataloader'].dataset.pipeline
        resizes = [t for t in pipeline if 'Resize' in t.type]
        assert len(resizes) == 1
        resize = resizes[0]
        assert (resize.scale, resize.keep_ratio) == (CANVAS, True)
        if hires:
            assert resize.type == 'ZoomResize'
            assert resize.max_source_scale == (2 * CANVAS[0], 2 * CANVAS[1])
            assert 'zoom_canvas_shape' in pipeline[-1].meta_keys
        else:
            assert resize.type == 'Resize'

    # ignored regions (iscrowd boxes) are neither positive nor negative
    train_cfg = cfg.model.train_cfg
    assigners = ([train_cfg.rpn.assigner, train_cfg.rcnn.assigner]
                 if 'rpn' in train_cfg else [train_cfg.assigner])
    assert [a.ignore_iof_thr for a in assigners] == [0.5] * len(assigners)

    # CocoMetric and DenseCocoMetric read the val dataloader's json;
    # ZoomRatioMetric with zoom; the model may give DenseCocoMetric's 500
    val = cfg.val_dataloader.dataset
    for evaluator in (cfg.val_evaluator, cfg.test_evaluator):
        assert [e.type for e in evaluator[:2]] == ['CocoMetric',
                                                   'DenseCocoMetric']
        assert [e.ann_file for e in evaluator[:2]] == [
            val.data_root + val.ann_file] * 2
        assert [e.type for e in evaluator[2:]] == (
            ['ZoomRatioMetric'] if moves_boxes(path) else [])
    test_cfg = cfg.model.test_cfg
    assert (test_cfg.rcnn if 'rcnn' in test_cfg else test_cfg
            ).max_per_img == 500


def cfg_options(*args: str) -> dict:
    """``--cfg-options`` parsed as mmdet's tools/train.py parses them."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--cfg-options', nargs='+', action=DictAction)
    return parser.parse_args(['--cfg-options', *args]).cfg_options


def data_roots(cfg: Config) -> List[str]:
    return [cfg[f'{split}_dataloader'].dataset.data_root
            for split in ('train', 'val', 'test')]


def test_data_root_moves_with_the_documented_overrides(monkeypatch):
    """configs/uav/README.md: ``--cfg-options data_root=...`` alone moves
    nothing (mmengine evaluates the config when it parses it); the
    documented keys, or the environment variable, move every reader."""
    path = 'configs/uav/visdrone/' \
        'faster-rcnn_r50_fpn_zoomdet_4xb2-24e_visdrone.py'
    default = 'data/VisDrone2019-DET/'
    json_file = 'annotations/val.json'

    cfg = Config.fromfile(osp.join(REPO, path))
    cfg.merge_from_dict(cfg_options('data_root=/data/visdrone/'))
    assert data_roots(cfg) == [default] * 3

    cfg = Config.fromfile(osp.join(REPO, path))
    cfg.merge_from_dict(cfg_options(
        'train_dataloader.dataset.data_root=/data/visdrone/',
        'val_dataloader.dataset.data_root=/data/visdrone/',
        'test_dataloader.dataset.data_root=/data/visdrone/',
        f'val_evaluator.0.ann_file=/data/visdrone/{json_file}',
        f'val_evaluator.1.ann_file=/data/visdrone/{json_file}',
        f'test_evaluator.0.ann_file=/data/visdrone/{json_file}',
        f'test_evaluator.1.ann_file=/data/visdrone/{json_file}'))
    assert data_roots(cfg) == ['/data/visdrone/'] * 3
    assert [e[i].ann_file for e in (cfg.val_evaluator, cfg.test_evaluator)
            for i in (0, 1)] == [f'/data/visdrone/{json_file}'] * 4
    assert cfg.val_evaluator[2].type == 'ZoomRatioMetric'

    monkeypatch.setenv('VISDRONE_ROOT', '/env/visdrone/')
    cfg = Config.fromfile(osp.join(REPO, path))
    assert data_roots(cfg) == ['/env/visdrone/'] * 3
    assert [e[i].ann_file for e in (cfg.val_evaluator, cfg.test_evaluator)
            for i in (0, 1)] == [f'/env/visdrone/{json_file}'] * 4


ZOOM_CONFIGS = [c for c in CONFIGS if is_zoomdet(c)]
#: the real-data ZoomDet configs (not the synthetic benchmark's)
PAPER_ZOOM_CONFIGS = [c for c in ZOOM_CONFIGS
                      if not c.startswith('configs/synthetic/')
                      and '_zoomdet' in osp.basename(c)
                      and '_zoomdet-rb' not in osp.basename(c)]
#: the real-data ZoomDet-rb configs (the zoom read off the backbone)
RB_CONFIGS = [c for c in ZOOM_CONFIGS if '_zoomdet-rb_' in osp.basename(c)
              and not c.startswith('configs/synthetic/')]
#: the real-data configs of the other zoom generators
GENERATOR_CONFIGS = [c for c in ZOOM_CONFIGS
                     if not c.startswith('configs/synthetic/')
                     and '_zoomdet' not in osp.basename(c)]


def test_every_real_data_zoom_config_is_listed():
    # UAV 3 x 2 x (zoomdet, zoomdet-paper, zoomdet-hires), COCO 3 + the 24e
    # RetinaNet, Argoverse-HD 2, DIOR 2
    assert len(PAPER_ZOOM_CONFIGS) == 18 + 4 + 2 + 2
    assert len(GENERATOR_CONFIGS) == 3 * 2 * 3  # UAV x detector x generator
    assert len(RB_CONFIGS) == 3 * 2  # UAV x detector


@pytest.mark.parametrize('path', RB_CONFIGS)
def test_zoomdet_rb_config_is_its_twin_with_the_zoom_on_the_backbone(path):
    """ZoomDet-rb: the paper's ZoomDet (the _zoomdet-paper_ config) without
    OffsetNet: the same zoom loss and evaluation, the same detector with its backbone wrapped, the
    offsets read off C3 (ResNet-50: 512 channels); 9,218 extra parameters
    over the uniform detector."""
    twin = load(path.replace('_zoomdet-rb_', '_zoomdet-paper_'))
    uniform = load(path.replace('_zoomdet-rb_', '_uniform_'))
    cfg = load(path)
    pre, pre_twin = cfg.model.data_preprocessor, twin.model.data_preprocessor
    assert pre.zoom_on == 'features' and 'offset_net' not in pre
    assert pre.zoom_loss == pre_twin.zoom_loss
    assert cfg.test_evaluator == twin.test_evaluator
    assert cfg.custom_hooks == twin.custom_hooks
    model, model_twin = dict(cfg.model), dict(twin.model)
    model.pop('data_preprocessor'), model_twin.pop('data_preprocessor')
    backbone = model.pop('backbone')
    assert backbone == dict(type='FeatureZoomBackbone', in_channels=512,
                            offset_level=1,
                            backbone=model_twin.pop('backbone'))
    assert model == model_twin
    register_all_modules()
    built = MODELS.build(without_pretrained(cfg.model))
    plain = MODELS.build(without_pretrained(uniform.model))
    extra = sum(p.numel() for p in built.parameters()) - sum(
        p.numel() for p in plain.parameters())
    assert extra == 2 * 512 * 9 + 2


@pytest.mark.parametrize('path', GENERATOR_CONFIGS)
def test_generator_config_matches_its_zoomdet_twin(path):
    """A generator's config is the paper's ZoomDet (its _zoomdet-paper_
    twin: the comparison rows run the paper's settings) with the zoom
    generator swapped (and, for LZU, the backbone wrapped): same loss preset, same
    ImageNet trunk for the learned saliency, same detector."""
    name = osp.basename(path)
    kind = next(k for k in ('saliency', 'fovea', 'lzu') if f'_{k}_' in name)
    twin = load(path.replace(f'_{kind}_', '_zoomdet-paper_'))
    cfg = load(path)
    pre, pre_twin = cfg.model.data_preprocessor, twin.model.data_preprocessor
    assert pre.zoom_loss == pre_twin.zoom_loss
    generator = pre.zoom_generator
    assert generator.type == {'saliency': 'SaliencyGenerator',
                              'fovea': 'KDEGenerator',
                              'lzu': 'SaliencyGenerator'}[kind]
    if kind == 'fovea':
        assert generator.prior == (cfg.train_dataloader.dataset.data_root
                                   + 'annotations/kde_prior_train.json')
    else:
        assert generator.saliency_net.init_cfg == \
            pre_twin.offset_net.init_cfg
    assert pre.get('box_space', 'zoomed') == (
        'uniform' if kind == 'lzu' else 'zoomed')
    model, model_twin = dict(cfg.model), dict(twin.model)
    model.pop('data_preprocessor'), model_twin.pop('data_preprocessor')
    if kind == 'lzu':
        assert model.pop('backbone') == dict(type='LZUBackbone',
                                             backbone=model_twin.pop(
                                                 'backbone'))
    assert model == model_twin
    register_all_modules()
    MODELS.build(without_pretrained(cfg.model.data_preprocessor))


@pytest.mark.parametrize('path', PAPER_ZOOM_CONFIGS)
def test_zoomdet_config_names_its_zoom_loss_and_trunk_weights(path):
    pre = load(path).model.data_preprocessor
    # the loss is stated, not ZoomLoss()'s defaults: the proxy's, or for the
    # paper's twins the released code's
    assert pre.zoom_loss.to_dict() == ({
        'type': 'ZoomLoss', 'preset': 'authors'} if '_zoomdet-paper_' in path
        else dict(type='ZoomLoss', alpha=2.0, beta=1.0, eps=1e-2,
                  loss_weight=1.0, reduction='mean', size_range=(0, 32)))
    # OffsetNet's trunk from ImageNet, as the detector's backbone
    assert pre.offset_net.init_cfg.to_dict() == {
        'type': 'Pretrained', 'checkpoint': 'torchvision://resnet18'}


def test_synthetic_zoom_loss_is_spelled_out():
    """The benchmark was tuned on these values; they must not follow a
    change of ZoomLoss()'s defaults."""
    pre = load('configs/synthetic/'
               'fcos_r18-slim_zoomdet_512x384_synthetic-drone.py'
               ).model.data_preprocessor
    assert pre.zoom_loss.to_dict() == dict(
        type='ZoomLoss', alpha=2.0, beta=1.0, eps=1e-2, loss_weight=1.0,
        reduction='mean', size_range=(0, 32))
    assert 'init_cfg' not in pre.offset_net  # offline: random init


def test_zoomdet_preprocessor_builds_offline(monkeypatch):
    """Building a config that points OffsetNet at torchvision:// reads
    nothing; the weights arrive with init_weights (not called here)."""
    from mmengine.runner.checkpoint import CheckpointLoader

    def no_download(*args, **kwargs):
        raise AssertionError(f'checkpoint read at build: {args}')

    monkeypatch.setattr(CheckpointLoader, 'load_checkpoint', no_download)
    register_all_modules()
    pre = load(PAPER_ZOOM_CONFIGS[0]).model.data_preprocessor
    module = MODELS.build(pre)
    assert module.zoom_generator.offset_net.pretrained == \
        'torchvision://resnet18'
    assert (module.zoom_generator.field, module.zoom_loss.alpha,
            module.zoom_loss.beta) == ('separable', 2.0, 1.0)


#: The zoom settings the UAV base ships, each the same-named variable of
#: the synthetic proxy's base that measured it.
CLAIMED = ('zoomdet_preprocessor', 'zoomdet_paper_preprocessor')


def zoom_settings(pre: dict) -> dict:
    """The settings of a built ZoomDetDataPreprocessor that the proxy
    measured (field, detection gradient, offset input, GT transform, loss
    shape), with every default resolved. Not compared, because the scale
    or the offline proxy sets them: the canvas, ``downsample``, the loss's
    ``size_range`` and OffsetNet's width and ImageNet init."""
    register_all_modules()
    module = MODELS.build(without_pretrained(pre))
    loss = module.zoom_loss
    return dict(field=module.zoom_generator.field,
                in_channels=module.zoom_generator.offset_net.in_channels,
                detection_grad=module.detection_grad,
                offset_input=module.offset_input,
                box_transform=module.box_transform,
                zoom_on=module.zoom_on, box_space=module.box_space,
                loss=(loss.alpha, loss.beta, loss.eps, loss.loss_weight,
                      loss.reduction))


@pytest.mark.parametrize('name', CLAIMED)
def test_uav_zoom_is_the_one_the_proxy_measured(name):
    """The proxy's rows and the UAV base that ships their settings cannot
    drift apart unnoticed (:func:`zoom_settings`)."""
    proxy = load('configs/synthetic/_base_/zoomdet.py')[name]
    uav = load('configs/uav/_base_/zoomdet.py')[name]
    assert zoom_settings(proxy) == zoom_settings(uav)
    # and every real-data ZoomDet config puts one of them in place: the
    # _zoomdet-paper_ twins the paper's, the others the proxy's best
    paper = name == 'zoomdet_paper_preprocessor'
    for path in PAPER_ZOOM_CONFIGS:
        if ('_zoomdet-paper_' in path) == paper:
            pre = load(path).model.data_preprocessor
            assert zoom_settings(pre) == zoom_settings(uav), path
