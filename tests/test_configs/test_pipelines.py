"""Every shipped config's train and test pipelines run on a real image file
with one GT box and pack what they promise: PackDetInputs fails on a meta
key no transform of its pipeline set (a test pipeline listing ``flip``)."""
import glob
import os
import os.path as osp

import cv2
import numpy as np
import pytest
import torch
from mmengine.config import Config
from mmengine.dataset import Compose
from mmengine.registry import init_default_scope

import zoomdet_mm  # noqa: F401  (registers ZoomResize and the datasets)
from mmdet.structures import DetDataSample

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
CONFIGS = sorted(
    osp.relpath(path, REPO)
    for path in glob.glob(osp.join(REPO, 'configs', '**', '*.py'),
                          recursive=True)
    if '_base_' not in osp.relpath(path, REPO).split(os.sep))
WIDTH, HEIGHT = 160, 120
BOX = [20.0, 30.0, 52.0, 54.0]  # x1, y1, x2, y2 in original pixels


@pytest.fixture(scope='module')
def image_file(tmp_path_factory) -> str:
    """A 160 x 120 JPEG: a gradient with a bright box where the GT is."""
    path = str(tmp_path_factory.mktemp('pipeline') / 'frame.jpg')
    y, x = np.mgrid[:HEIGHT, :WIDTH]
    img = np.stack([x * 255 // WIDTH, y * 255 // HEIGHT,
                    np.full_like(x, 90)], axis=-1).astype(np.uint8)
    x1, y1, x2, y2 = (int(v) for v in BOX)
    img[y1:y2, x1:x2] = 250
    assert cv2.imwrite(path, img)
    return path


def data_info(path: str) -> dict:
    """What mmdet's CocoDataset.parse_data_info gives a pipeline."""
    return dict(img_path=path, img_id=7, seg_map_path=None, height=HEIGHT,
                width=WIDTH,
                instances=[dict(bbox=list(BOX), bbox_label=1,
                                ignore_flag=0)])


def test_every_config_is_covered():
    # UAV (incl. 3 x 2 x 3 of the other generators), COCO, synthetic
    assert len(CONFIGS) == 18 + 18 + 5 + 9


@pytest.mark.parametrize('split', ['train', 'test'])
@pytest.mark.parametrize('path', CONFIGS)
def test_pipeline_packs_every_meta_key_it_lists(path, split, image_file):
    cfg = Config.fromfile(osp.join(REPO, path))
    init_default_scope(cfg.get('default_scope', 'mmdet'))
    pipeline = Compose(cfg[f'{split}_dataloader'].dataset.pipeline)
    pack = pipeline.transforms[-1]
    assert type(pack).__name__ == 'PackDetInputs'

    torch.manual_seed(0)
    np.random.seed(0)
    out = pipeline(data_info(image_file))

    sample = out['data_samples']
    assert isinstance(sample, DetDataSample)
    meta = sample.metainfo
    assert set(pack.meta_keys) <= set(meta), path
    h, w = meta['img_shape']
    assert out['inputs'].shape == (3, h, w)
    assert out['inputs'].dtype == torch.uint8
    assert meta['ori_shape'] == (HEIGHT, WIDTH)
    sx, sy = meta['scale_factor']
    assert (sx, sy) == pytest.approx((w / WIDTH, h / HEIGHT), abs=1e-3)
    if 'zoom_canvas_shape' in meta:  # ZoomResize: never below the canvas
        ch, cw = meta['zoom_canvas_shape']
        assert h >= ch and w >= cw

    # the one GT box, moved by the resize (and the flip, in training) when
    # loaded before it; mmdet's test order loads it after the resize, so it
    # stays in original pixels, where the evaluator compares
    boxes = sample.gt_instances.bboxes
    boxes = boxes.tensor if hasattr(boxes, 'tensor') else boxes
    steps = [type(t).__name__ for t in pipeline.transforms]
    resize = [i for i, name in enumerate(steps) if 'Resize' in name]
    assert len(resize) == 1, steps
    if steps.index('LoadAnnotations') > resize[0]:
        sx = sy = 1.0
    want = torch.tensor([[BOX[0] * sx, BOX[1] * sy, BOX[2] * sx,
                          BOX[3] * sy]])
    if meta.get('flip', False):
        assert meta['flip_direction'] == 'horizontal'
        want = torch.stack([w - want[:, 2], want[:, 1], w - want[:, 0],
                            want[:, 3]], dim=1)
    torch.testing.assert_close(boxes, want)
    assert sample.gt_instances.labels.tolist() == [1]
    if split == 'train':  # every training pipeline flips, and says so
        assert 'RandomFlip' in [type(t).__name__
                                for t in pipeline.transforms]
        assert {'flip', 'flip_direction'} <= set(meta)
