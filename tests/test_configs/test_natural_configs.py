"""The paper's natural-scene (Argoverse-HD, COCO: Table 4) and remote-sensing
(DIOR: Table 5) configs: each builds its detector without fetching weights,
follows the setting its header names, and its _zoomdet_ twin is the uniform
config plus the zoom."""
import functools
import os.path as osp
from typing import Any

import pytest
from mmengine.config import Config, ConfigDict

import zoomdet_mm  # noqa: F401  (registers the datasets and models)
from mmdet.registry import DATASETS, MODELS
from mmdet.utils import register_all_modules

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
ARGOVERSE = [
    f'configs/argoverse/retinanet_r50_fpn_{variant}_4xb2-12e_argoverse-hd.py'
    for variant in ('uniform', 'zoomdet', 'zoomdet-hires')
]
COCO = [f'configs/zoomdet/retinanet_r50_fpn_{variant}_4xb2-24e_coco.py'
        for variant in ('uniform', 'zoomdet')]
DIOR = [f'configs/dior/{detector}_r50_fpn_{variant}_4xb2-24e_dior.py'
        for detector in ('faster-rcnn', 'retinanet')
        for variant in ('uniform', 'zoomdet')]
CONFIGS = ARGOVERSE + COCO + DIOR
#: config -> (dataset type, number of classes)
DATASET = {
    **{path: ('ArgoverseHDDataset', 8) for path in ARGOVERSE},
    **{path: ('CocoDataset', 80) for path in COCO},
    **{path: ('DIORDataset', 20) for path in DIOR},
}
COCO_RETINANET = ('https://download.openmmlab.com/mmdetection/v2.0/'
                  'retinanet/retinanet_r50_fpn_1x_coco/'
                  'retinanet_r50_fpn_1x_coco_20200130-c2398f9e.pth')
#: the zoom every ZoomDet config here takes from ../uav/_base_/zoomdet.py
ZOOM = Config.fromfile(osp.join(REPO, 'configs/uav/_base_/zoomdet.py')
                       ).zoomdet_preprocessor.to_dict()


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


def evaluators(cfg: Config, key: str) -> list:
    value = cfg[key]
    return list(value) if isinstance(value, (list, tuple)) else [value]


def is_zoomdet(path: str) -> bool:
    return '_zoomdet' in osp.basename(path)


def test_the_configs_exist():
    for path in CONFIGS:
        assert osp.isfile(osp.join(REPO, path)), path


@pytest.mark.parametrize('path', CONFIGS)
def test_config_builds_its_detector_offline(path, monkeypatch):
    """No checkpoint is read when the model is built: the backbone's and
    OffsetNet's weights come with init_weights, Argoverse's COCO detector
    with the runner's load_from."""
    from mmengine.runner.checkpoint import CheckpointLoader

    def no_download(*args, **kwargs):
        raise AssertionError(f'checkpoint read at build: {args}')

    monkeypatch.setattr(CheckpointLoader, 'load_checkpoint', no_download)
    cfg = load(path)
    dataset_type, num_classes = DATASET[path]
    for split in ('train', 'val', 'test'):
        assert cfg[f'{split}_dataloader'].dataset.type == dataset_type
    assert len(DATASETS.get(dataset_type).METAINFO['classes']) == num_classes

    register_all_modules()
    model = MODELS.build(without_pretrained(cfg.model))
    head = model.roi_head.bbox_head if hasattr(model, 'roi_head') else \
        model.bbox_head
    assert head.num_classes == num_classes
    assert type(model).__name__ == (
        'FasterRCNN' if 'faster-rcnn' in path else 'RetinaNet')
    hooks = [h['type'] for h in cfg.get('custom_hooks', [])]
    preprocessor = type(model.data_preprocessor).__name__
    if is_zoomdet(path):
        assert preprocessor == 'ZoomDetDataPreprocessor'
        assert hooks == ['BoxWarpHook']
        pre = cfg.model.data_preprocessor.to_dict()
        assert {k: pre[k] for k in ZOOM} == ZOOM  # ../uav/_base_/zoomdet.py
        assert 'zoomdet_mm' in cfg.custom_imports.imports
    else:
        assert preprocessor == 'DetDataPreprocessor'
        assert 'BoxWarpHook' not in hooks
    if dataset_type != 'CocoDataset':
        assert 'zoomdet_mm' in cfg.custom_imports.imports


def resizes(cfg: Config, split: str) -> list:
    pipeline = cfg[f'{split}_dataloader'].dataset.pipeline
    return [t for t in pipeline if 'Resize' in t.type]


def assert_schedule(cfg: Config, epochs: int, milestones: list) -> None:
    assert cfg.train_cfg.max_epochs == epochs
    optimizer = cfg.optim_wrapper.optimizer
    assert (optimizer.type, optimizer.lr, optimizer.momentum,
            optimizer.weight_decay) == ('SGD', 0.01, 0.9, 1e-4)
    steps = [s for s in cfg.param_scheduler if s.type == 'MultiStepLR']
    assert [(s.milestones, s.gamma, s.end) for s in steps] == [
        (milestones, 0.1, epochs)]
    warmup, = [s for s in cfg.param_scheduler if s.type == 'LinearLR']
    assert (warmup.by_epoch, warmup.end) == (False, 500)
    # lr 0.01 for 4 GPUs x 2 images (the "4xb2" of the names)
    assert cfg.train_dataloader.batch_size == 2
    assert cfg.auto_scale_lr == dict(enable=False, base_batch_size=8)


def assert_canvas(cfg: Config, path: str, canvas, max_source=None) -> None:
    for split in ('train', 'val', 'test'):
        resize, = resizes(cfg, split)
        assert (resize.scale, resize.keep_ratio) == (canvas, True)
        if 'zoomdet-hires' in path:
            assert resize.type == 'ZoomResize'
            assert resize.max_source_scale == max_source
            pipeline = cfg[f'{split}_dataloader'].dataset.pipeline
            assert 'zoom_canvas_shape' in pipeline[-1].meta_keys
        else:
            assert resize.type == 'Resize'


def assert_evaluators(cfg: Config, path: str, ann_file: str) -> None:
    for key in ('val_evaluator', 'test_evaluator'):
        metrics = evaluators(cfg, key)
        assert metrics[0].type == 'CocoMetric'
        assert metrics[0].ann_file == ann_file
        assert [m.type for m in metrics[1:]] == (
            ['ZoomRatioMetric'] if is_zoomdet(path) else [])


@pytest.mark.parametrize('path', ARGOVERSE)
def test_argoverse_follows_the_authors_setting(path):
    """Table 4 (Argo): RetinaNet as FOVEA and LZU, the authors' released
    setting: COCO RetinaNet fine-tuned 12 epochs on a 960 x 600 canvas."""
    cfg = load(path)
    assert_schedule(cfg, 12, [8, 11])
    assert cfg.load_from == COCO_RETINANET
    assert_canvas(cfg, path, (960, 600), max_source=(1920, 1200))
    root = cfg.train_dataloader.dataset.data_root
    assert root == 'data/Argoverse/'
    for split, json_file in (('train', 'train'), ('val', 'val'),
                             ('test', 'val')):
        dataset = cfg[f'{split}_dataloader'].dataset
        assert dataset.ann_file == f'Argoverse-HD/annotations/{json_file}' \
            '.json'
        assert dataset.data_prefix == dict(img='Argoverse-1.1/tracking/')
    assert_evaluators(cfg, path, root + 'Argoverse-HD/annotations/val.json')


@pytest.mark.parametrize('path', COCO)
def test_coco_follows_the_paper_setting(path):
    """Table 4 (COCO): RetinaNet, the paper's 24 epochs at lr 0.01 on four
    GPUs, 800 x 1333."""
    cfg = load(path)
    assert_schedule(cfg, 24, [16, 22])
    assert_canvas(cfg, path, (1333, 800))
    assert cfg.train_dataloader.dataset.ann_file == \
        'annotations/instances_train2017.json'
    val = cfg.val_dataloader.dataset
    assert_evaluators(cfg, path, val.data_root + val.ann_file)


@pytest.mark.parametrize('path', DIOR)
def test_dior_follows_the_uav_setting(path):
    """Table 5: "the training setting and hyperparameters are the same" as
    the UAV experiments; trained on trainval, evaluated on test."""
    cfg = load(path)
    assert_schedule(cfg, 24, [16, 22])
    assert_canvas(cfg, path, (1333, 800))
    root = cfg.train_dataloader.dataset.data_root
    assert root == 'data/DIOR/'
    for split, json_file in (('train', 'trainval'), ('val', 'test'),
                             ('test', 'test')):
        dataset = cfg[f'{split}_dataloader'].dataset
        assert dataset.ann_file == f'annotations/{json_file}.json'
        assert dataset.data_prefix == dict(img='')
    assert_evaluators(cfg, path, root + 'annotations/test.json')
    train_cfg = cfg.model.train_cfg
    assigners = ([train_cfg.rpn.assigner, train_cfg.rcnn.assigner]
                 if 'rpn' in train_cfg else [train_cfg.assigner])
    assert [a.ignore_iof_thr for a in assigners] == [0.5] * len(assigners)


@pytest.mark.parametrize('path', [p for p in CONFIGS if is_zoomdet(p)])
def test_zoomdet_config_is_its_uniform_twin_plus_the_zoom(path):
    cfg = load(path)
    twin = load(path.replace('_zoomdet-hires_', '_uniform_').replace(
        '_zoomdet_', '_uniform_'))
    model, model_twin = dict(cfg.model), dict(twin.model)
    pre = model.pop('data_preprocessor')
    model_twin.pop('data_preprocessor')
    assert model == model_twin
    assert pre.type == 'ZoomDetDataPreprocessor'
    for key in ('train_cfg', 'optim_wrapper', 'param_scheduler',
                'load_from'):
        assert cfg.get(key) == twin.get(key), key
    if 'zoomdet-hires' not in path:
        for split in ('train', 'val', 'test'):
            assert cfg[f'{split}_dataloader'] == twin[f'{split}_dataloader']
    for key in ('val_evaluator', 'test_evaluator'):
        assert evaluators(cfg, key) == evaluators(twin, key) + [
            dict(type='ZoomRatioMetric')]


@pytest.mark.parametrize('variable, path, json_file', [
    ('ARGOVERSE_ROOT', ARGOVERSE[1], 'Argoverse-HD/annotations/val.json'),
    ('DIOR_ROOT', DIOR[1], 'annotations/test.json'),
])
def test_data_root_moves_with_its_environment_variable(
        monkeypatch, variable, path, json_file):
    monkeypatch.setenv(variable, '/env/data/')
    cfg = Config.fromfile(osp.join(REPO, path))
    assert [cfg[f'{split}_dataloader'].dataset.data_root
            for split in ('train', 'val', 'test')] == ['/env/data/'] * 3
    assert [evaluators(cfg, key)[0].ann_file
            for key in ('val_evaluator', 'test_evaluator')] == [
                f'/env/data/{json_file}'] * 2
