"""Every shipped config's train and test pipelines run on a real image file
with one GT box and pack what they promise: PackDetInputs fails on a meta
key no transform of its pipeline set (a test pipeline listing ``flip``).

mmyolo's configs (``yolov8_*``, skipped when the optional mmyolo is not
installed) differ in three ways handled here: their resizes record
``img_shape`` as ``(h, w, c)``; their test pipelines letterbox (a
``YOLOv5KeepRatioResize`` then a ``LetterResize`` that pads, ``pad_param``);
and their training pipelines mix images (``Mosaic``): the mix draws the
other images from ``results['dataset']`` (mmyolo's datasets put themselves
there), here a one-image dataset of the same file, and the mixed image's
boxes are pasted copies, cropped and scaled at random, so only their
labels and that they lie inside the image are checked.
"""
import copy
import glob
import os
import os.path as osp
import random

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


class OneImageDataset:
    """What a mixing transform reads of ``results['dataset']``: every
    index is the one image."""

    def __init__(self, info: dict) -> None:
        self.info = info

    def __len__(self) -> int:
        return 1

    def get_data_info(self, index: int) -> dict:
        return copy.deepcopy(self.info)


def test_every_config_is_covered():
    # UAV: 3 datasets x (2 detectors x (uniform, ZoomDet, ZoomDet-paper,
    # ZoomDet-hires, ZoomDet-rb, 3 other generators) + YOLOv8-s uniform /
    # ZoomDet); COCO
    # (1x and the paper's 24e RetinaNet); synthetic (FCOS's 12 with
    # ZoomDet's twin packing the offset input in the workers, Faster
    # R-CNN's and RetinaNet's uniform / ZoomDet / ZoomDet-paper);
    # Argoverse-HD; DIOR
    assert len(CONFIGS) == 3 * (2 * 8 + 2) + (5 + 2) + 13 + 2 * 3 + 3 + 4


@pytest.mark.parametrize('split', ['train', 'test'])
@pytest.mark.parametrize('path', CONFIGS)
def test_pipeline_packs_every_meta_key_it_lists(path, split, image_file):
    if osp.basename(path).startswith('yolov8_'):
        pytest.importorskip('mmyolo', reason='an mmyolo config; mmyolo is '
                            'the optional yolo extra: pip install -e .[yolo]')
    cfg = Config.fromfile(osp.join(REPO, path))
    init_default_scope(cfg.get('default_scope', 'mmdet'))
    pipeline = Compose(cfg[f'{split}_dataloader'].dataset.pipeline)
    pack = pipeline.transforms[-1]
    assert type(pack).__name__ in ('PackDetInputs', 'PackZoomDetInputs')

    torch.manual_seed(0)
    np.random.seed(0)
    random.seed(0)  # mmyolo's Mosaic draws from Python's random
    info = data_info(image_file)
    mixed = any(hasattr(t, 'mix_img_transform') for t in pipeline.transforms)
    if mixed:
        info['dataset'] = OneImageDataset(data_info(image_file))
    out = pipeline(info)

    sample = out['data_samples']
    assert isinstance(sample, DetDataSample)
    meta = sample.metainfo
    assert set(pack.meta_keys) <= set(meta), path
    h, w = meta['img_shape'][:2]
    assert out['inputs'].shape == (3, h, w)
    assert out['inputs'].dtype == torch.uint8
    assert meta['ori_shape'] == (HEIGHT, WIDTH)
    boxes = sample.gt_instances.bboxes
    boxes = boxes.tensor if hasattr(boxes, 'tensor') else boxes
    if mixed:  # copies of the GT box, cropped to the image
        labels = sample.gt_instances.labels.tolist()
        assert len(boxes) and labels == [1] * len(boxes)
        assert (boxes >= 0).all() and (boxes[:, 2::2] <= w).all()
        assert (boxes[:, 3::2] <= h).all()
        assert split == 'train' and {'flip', 'flip_direction'} <= set(meta)
        return
    sx, sy = meta['scale_factor']
    top, bottom, left, right = meta.get('pad_param', (0, 0, 0, 0))
    assert (sx, sy) == pytest.approx(((w - left - right) / WIDTH,
                                      (h - top - bottom) / HEIGHT), abs=1e-3)
    if 'zoom_canvas_shape' in meta:  # ZoomResize: never below the canvas
        ch, cw = meta['zoom_canvas_shape']
        assert h >= ch and w >= cw

    # the one GT box, moved by the resize (and the flip, in training) when
    # loaded before it; mmdet's test order loads it after the resize, so it
    # stays in original pixels, where the evaluator compares
    steps = [type(t).__name__ for t in pipeline.transforms]
    resize = [i for i, name in enumerate(steps) if 'Resize' in name]
    # mmyolo's letterbox: a keep-ratio resize, then the padding
    assert len(resize) == 1 or [steps[i] for i in resize] == [
        'YOLOv5KeepRatioResize', 'LetterResize'], steps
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
