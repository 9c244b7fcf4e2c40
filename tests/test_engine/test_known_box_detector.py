"""Every zoom method's predictions reach the evaluator in original-image
pixels: a detector whose boxes are known, under a non-uniform zoom,
through ``Runner.test()`` and ``CocoMetric``.

``RedBlobOracle`` boxes every red blob of what it is fed (every tiny-set
object has R >= 170, the sea R <= ~115), in the pixels of that input, as
mmdet's heads predict: the zoomed canvas for ZoomDet and FOVEA (zoomed
space), the zoomed features for ZoomDet-rb, the unzoomed (uniform)
features for LZU. For FOVEA's original-space training the head itself
must map its boxes to the uniform canvas, so there the oracle is a
``FoveaFCOSHead`` fed blob maps (``RedBlobFoveaHead``). Whatever maps the
boxes back (the hook, the grid, FOVEA's head, the source's scale factor,
the uniform canvas) must bring them onto the GT: AP50 and AP75 > 0.9,
where a missing or wrong mapping gives boxes that miss the small objects. The test
pipeline resizes the 96 x 128 images by 1.5, so the scale factor is not 1.
``ZoomRatioMetric`` shows the zoom is not the uniform resize.
"""
import copy
import os.path as osp
from typing import List, Optional

import cv2
import numpy as np
import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from mmdet.models.detectors import BaseDetector
from mmdet.registry import METRICS, MODELS
from mmdet.structures import DetDataSample
from mmengine.evaluator import BaseMetric
from mmengine.model import BaseModule
from mmengine.runner import Runner
from mmengine.structures import InstanceData
from zoom_helpers import boxes_of, zoomdet_cfg

from zoomdet_mm.models import FoveaFCOSHead
from zoomdet_mm.structures import ZoomFrame

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
YOLO_ZOOM_CFG = ('configs/uav/visdrone/'
                 'yolov8_s_zoomdet_syncbn_fast_8xb16-500e_visdrone.py')
RED_THRESHOLD = 140.0
UNIFORM_BOXES = ('lzu', 'fovea-original')  # box_space='uniform'
TEST_SCALE = (192, 144)  # (w, h): 1.5 x the tiny images


def red_blobs(red: torch.Tensor, green: torch.Tensor):
    """The 8-connected blobs with ``red > 140`` of one ``(H, W)`` map:
    ``(N, 4)`` xyxy boxes in its pixels (pixel ``i`` covers
    ``[i, i + 1)``), their ``(N,)`` areas in pixels and labels, read from
    the blob's mean green (boat white, swimmer orange, buoy red)."""
    r, g = red.detach().cpu().numpy(), green.detach().cpu().numpy()
    count, blobs, stats, _ = cv2.connectedComponentsWithStats(
        (r > RED_THRESHOLD).astype(np.uint8), connectivity=8)
    boxes, areas, labels = [], [], []
    for k in range(1, count):
        x, y, bw, bh, area = stats[k]
        boxes.append([x, y, x + bw, y + bh])
        areas.append(float(area))
        mean_g = float(g[blobs == k].mean())
        labels.append(1 if mean_g > 180 else 2 if mean_g < 75 else 0)
    return (torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
            torch.tensor(areas, dtype=torch.float32),
            torch.tensor(labels, dtype=torch.long))


@MODELS.register_module(force=True)
class ImageAsLevels(BaseModule):
    """A stand-in backbone: level 0 is its input itself (stride 1), level 1
    its 8 x 8 mean (stride 8), a smooth map to read offsets from."""

    def __init__(self, init_cfg: Optional[dict] = None) -> None:
        super().__init__(init_cfg=init_cfg)

    def forward(self, inputs: torch.Tensor) -> tuple:
        return inputs, F.avg_pool2d(inputs, 8, ceil_mode=True)


@MODELS.register_module(force=True)
class RedBlobOracle(BaseDetector):
    """Boxes each 8-connected blob with R > 140 of the image, or of the
    first level of ``backbone`` (the image, resampled by a feature zoom),
    ``xyxy`` in the pixels of that map (pixel ``i`` covers ``[i, i + 1)``),
    divided by ``scale_factor`` like a head's ``rescale``. The label is
    read from the blob's mean green (boat white, swimmer orange, buoy red),
    the score grows with its area (no ties)."""

    def __init__(self, data_preprocessor: Optional[dict] = None,
                 backbone: Optional[dict] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(data_preprocessor=data_preprocessor,
                         init_cfg=init_cfg)
        self.backbone = MODELS.build(backbone) if backbone else None

    def extract_feat(self, batch_inputs: torch.Tensor) -> torch.Tensor:
        if self.backbone is None:
            return batch_inputs
        return self.backbone(batch_inputs)[0]

    def predict(self, batch_inputs: torch.Tensor,
                batch_data_samples: List[DetDataSample],
                rescale: bool = True) -> List[DetDataSample]:
        pre = self.data_preprocessor
        pixels = self.extract_feat(batch_inputs) * pre.std + pre.mean
        red, green = (0, 1) if pre._channel_conversion else (2, 1)
        for image, sample in zip(pixels, batch_data_samples):
            h, w = sample.img_shape[:2]
            boxes, areas, labels = red_blobs(image[red, :h, :w],
                                             image[green, :h, :w])
            if rescale:
                sx, sy = sample.scale_factor
                boxes = boxes / boxes.new_tensor([sx, sy, sx, sy])
            sample.pred_instances = InstanceData(
                bboxes=boxes, scores=areas / (areas + 100.0), labels=labels)
        return batch_data_samples

    def loss(self, *args, **kwargs):
        raise NotImplementedError('RedBlobOracle does not train')

    def _forward(self, *args, **kwargs):
        raise NotImplementedError


@MODELS.register_module(force=True)
class RedBlobFoveaHead(FoveaFCOSHead):
    """``FoveaFCOSHead`` whose maps are an oracle's, so that its own
    prediction path (FCOS's decoding at its points, then FOVEA's map ``u``
    from the zoomed canvas to the uniform one) is what is tested: one
    level at stride 1 (the zoomed image, ``ImageAsLevels``' level 0), and
    for each red blob of it (``red_blobs``) the point at its box centre
    scores its class (the larger the blob, the higher: no ties) with the
    distances to the box's edges; every other point scores ~0.

    Args:
        mean, std: the data preprocessor's, to read the pixels back.
        red: the channel of red in the canvas (2: BGR).
    """

    def __init__(self, mean: List[float], std: List[float], red: int = 2,
                 **kwargs) -> None:
        super().__init__(strides=(1, ), regress_ranges=((-1, 1e8), ),
                         stacked_convs=0, feat_channels=4, norm_cfg=None,
                         **kwargs)
        self.pixel_mean = torch.tensor(mean).view(-1, 1, 1)
        self.pixel_std = torch.tensor(std).view(-1, 1, 1)
        self.red = red

    def forward(self, x: tuple) -> tuple:
        pixels = x[0] * self.pixel_std + self.pixel_mean
        b, _, h, w = pixels.shape
        cls = pixels.new_full((b, self.num_classes, h, w), -10.0)
        dist = pixels.new_zeros((b, 4, h, w))
        for i in range(b):
            boxes, areas, labels = red_blobs(pixels[i, self.red],
                                             pixels[i, 1])
            for (x0, y0, x1, y1), area, label in zip(boxes.tolist(),
                                                     areas, labels):
                # the point (j + 0.5, k + 0.5) of FCOS's stride-1 level
                j, k = int(x0 + x1) // 2, int(y0 + y1) // 2
                cls[i, label, k, j] = 4.0 + float(area) / 100.0
                dist[i, :, k, j] = torch.tensor(
                    [j + 0.5 - x0, k + 0.5 - y0, x1 - j - 0.5,
                     y1 - k - 0.5])
        return [cls], [dist], [pixels.new_full((b, 1, h, w), 10.0)]


@METRICS.register_module(force=True)
class BoxRatioSpread(BaseMetric):
    """``ZRbox_dev``: the mean ``|ratio - 1|`` of the GT boxes' box ratios
    that the hook puts on each sample (``zoom_gt_ratios``), so a zoom that
    magnifies some objects and shrinks others, whose mean ``ZRbox`` is
    near 1, still shows it is not the uniform resize."""

    default_prefix: Optional[str] = 'spread'

    def process(self, data_batch: dict, data_samples: List[dict]) -> None:
        for sample in data_samples:
            self.results.append(torch.as_tensor(
                sample['zoom_gt_ratios']['box']).float().reshape(-1))

    def compute_metrics(self, results: list) -> dict:
        return dict(ZRbox_dev=float((torch.cat(results) - 1).abs().mean()))


def kde(**kwargs) -> dict:
    """FOVEA's KDE from the test GT (an oracle saliency: a strong zoom
    onto every object)."""
    return dict(dict(type='KDEGenerator', bandwidth=6.0, amplitude=4.0,
                     learnable=False, lattice=(13, 17), jitter=0.0,
                     test_saliency='gt'), **kwargs)


def method_cfg(method: str, tiny_coco: dict, work_dir: str):
    """The tiny FCOS config's data and preprocessor (caffe mean, std 1,
    BGR) under ``method``'s zoom, with ``RedBlobOracle`` as the model."""
    backbone = None
    if method == 'zoomdet':
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir, field='separable')
    elif method == 'fovea':
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir, zoom_generator=kde())
    elif method == 'fovea-original':
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir, zoom_generator=kde(),
                          box_space='uniform')
    elif method == 'lzu':
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir, zoom_generator=kde(),
                          box_space='uniform')
        backbone = dict(type='LZUBackbone',
                        backbone=dict(type='ImageAsLevels'))
    elif method == 'zoomdet-rb':
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir, zoom_on='features')
        backbone = dict(type='FeatureZoomBackbone', in_channels=3,
                        offset_level=1, field='separable',
                        backbone=dict(type='ImageAsLevels'))
    elif method == 'two-pass':
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir,
                          zoom_generator=kde(test_saliency='previous'))
    else:
        raise KeyError(method)
    pre = cfg.model.data_preprocessor
    inner = dict(type='RedBlobOracle', data_preprocessor=pre)
    if backbone is not None:
        inner['backbone'] = backbone
    if method == 'fovea-original':  # the head predicts, as in FCOS
        inner = dict(
            type='FCOS', data_preprocessor=pre,
            backbone=dict(type='ImageAsLevels'), neck=None,
            bbox_head=dict(type='RedBlobFoveaHead', num_classes=3,
                           in_channels=3, mean=pre.mean, std=pre.std,
                           red=0 if pre.get('bgr_to_rgb') else 2),
            test_cfg=dict(nms_pre=1000, min_bbox_size=0, score_thr=0.5,
                          nms=dict(type='nms', iou_threshold=0.6),
                          max_per_img=100))
    cfg.model = inner if method != 'two-pass' else dict(
        type='TwoPassZoomDetector', detector=inner, first_pass='uniform',
        score_thr=0.3)
    for step in cfg.test_dataloader.dataset.pipeline:
        if step['type'] == 'Resize':
            step['scale'] = TEST_SCALE
    cfg.test_evaluator = [cfg.test_evaluator, dict(type='ZoomRatioMetric'),
                          dict(type='BoxRatioSpread')]
    return cfg


def perturb(model: nn.Module, method: str) -> None:
    """A non-uniform learned zoom where the zoom is learned: random output
    weights of ZoomDet's OffsetNet (separable: sampling densities, no
    fold) and of ZoomDet-rb's offset convolution (on the 8 x 8 means,
    separable too). A random free offset field folds (0.01 here gives
    ZoomDet ZR_s 0.27): no mapping could then bring the boxes back."""
    gen = torch.Generator().manual_seed(0)
    if method == 'zoomdet':
        conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
        scale = 0.05
    elif method == 'zoomdet-rb':
        conv = model.backbone.zoom_generator.offset_net.conv
        scale = 1e-2
    else:
        return
    with torch.no_grad():
        conv.weight.copy_(torch.randn(conv.weight.shape, generator=gen)
                          * scale)


@pytest.mark.parametrize('method', ['zoomdet', 'fovea', 'fovea-original',
                                    'two-pass', 'lzu', 'zoomdet-rb'])
def test_known_boxes_come_back_in_original_pixels(method, tiny_coco,
                                                  tmp_path):
    cfg = method_cfg(method, tiny_coco, str(tmp_path))
    runner = Runner.from_cfg(copy.deepcopy(cfg))
    perturb(runner.model, method)
    metrics = runner.test()
    # AP75 too: a box left in the zoomed canvas, ~10 % larger per side
    # around its object, still overlaps it by IoU > 0.5 (FOVEA's head
    # without its map u: AP50 1.0, AP75 0.29)
    assert metrics['coco/bbox_mAP_50'] > 0.9, metrics
    assert metrics['coco/bbox_mAP_75'] > 0.9, metrics
    # the zoom is not the uniform resize (FOVEA's KDE on the GT magnifies
    # the objects; the random fields move them by ~9-20 %)
    if method in UNIFORM_BOXES:
        # the metric reads the boxes' grid, the uniform resize here
        assert metrics['zoom/ZRbox_s'] == 1.0
        assert image_zoom_ratio(runner) > 1.2
    else:
        assert metrics['spread/ZRbox_dev'] > 0.05, metrics


def image_zoom_ratio(runner: Runner) -> float:
    """The mean box ratio of the first test batch's GT under the image's
    zoom (each sample's ``zoom_feature_grid``) for the methods whose boxes
    stay in the uniform canvas."""
    batch = next(iter(runner.test_dataloader))
    with torch.no_grad():
        data = runner.model.data_preprocessor(batch, False)
    ratios = [ZoomFrame.of_meta(s.zoom_source_meta, s.zoom_feature_grid)
              .zoom_ratios(boxes_of(s.gt_instances))['box']
              for s in data['data_samples']]
    return float(torch.cat(ratios).mean())


def test_yolo_preprocessors_known_boxes_come_back_in_original_pixels(
        tiny_coco, tmp_path):
    """The shipped VisDrone YOLOv8 ZoomDet config's data and test loop
    (mmyolo's letterbox: ``pad_param``) with ``RedBlobOracle`` behind
    ``ZoomDetYOLOv5DataPreprocessor`` and a perturbed OffsetNet."""
    pytest.importorskip('mmyolo', reason='mmyolo is the optional yolo '
                        'extra (pip install -e .[yolo]); not installed')
    from mmengine.config import Config
    from mmengine.registry import init_default_scope
    init_default_scope('mmyolo')
    try:
        cfg = Config.fromfile(osp.join(REPO, YOLO_ZOOM_CFG))
        pre = cfg.model.data_preprocessor
        pre.update(offset_net=dict(type='OffsetNet', base_channels=16),
                   field='separable')  # a random free field folds
        cfg.model = dict(type='mmdet.RedBlobOracle', data_preprocessor=pre)
        cfg.work_dir = str(tmp_path)
        loader = cfg.test_dataloader
        loader.dataset.update(
            data_root=tiny_coco['data_root'], ann_file=tiny_coco['ann_file'],
            data_prefix=dict(img=tiny_coco['img_prefix']),
            metainfo=dict(classes=tiny_coco['classes']))
        for step in loader.dataset.pipeline:  # mmyolo's 640 x 640 at 192
            for key in ('img_scale', 'scale'):
                if key in step:
                    step[key] = (192, 192)
        loader.update(batch_size=2, num_workers=0, persistent_workers=False,
                      pin_memory=False)
        ann = osp.join(tiny_coco['data_root'], tiny_coco['ann_file'])
        for metric in cfg.test_evaluator:
            if 'ann_file' in metric:
                metric.ann_file = ann
        cfg.test_evaluator.append(dict(type='mmdet.BoxRatioSpread'))
        cfg.train_dataloader = cfg.train_cfg = cfg.optim_wrapper = None
        cfg.val_cfg = cfg.val_dataloader = cfg.val_evaluator = None
        cfg.param_scheduler = None
        cfg.custom_hooks = [h for h in cfg.custom_hooks
                            if h['type'].endswith('BoxWarpHook')]
        cfg.env_cfg.dist_cfg = dict(backend='gloo')
        cfg.load_from = None
        runner = Runner.from_cfg(Config(cfg.to_dict(),
                                        format_python_code=False))
        conv = runner.model.data_preprocessor.zoom_generator.offset_net \
            .offset_conv
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            conv.weight.copy_(torch.randn(conv.weight.shape, generator=gen)
                              * 2.0)
        metrics = runner.test()
    finally:
        init_default_scope('mmdet')
    assert metrics['coco/bbox_mAP_50'] > 0.9, metrics
    assert metrics['coco/bbox_mAP_75'] > 0.9, metrics
    # the preset's field saturates: x2 the weights gives ~0.048
    assert metrics['spread/ZRbox_dev'] > 0.03, metrics
