"""Sliced inference (SAHI) with zoomdet_mm models: zoomdet_mm.apis.sahi and
tools/analysis/sliced_eval.py.

Two kinds of detector:
- the tiny FCOS of ``tiny_configs`` (random weights, score_thr 0, so every
  pass returns many boxes): at zero offsets its ZoomDet twin must give the
  plain detector's sliced prediction, box for box;
- ``ColourOracle``, a detector whose predictions are known: it thresholds
  the red channel of the canvas it is fed (every tiny-set object has
  R >= 170, the sea R <= ~115) and boxes each connected blob, in canvas
  pixels, as mmdet's heads do. Whatever moves the boxes between canvas,
  slice and image (the resize, the zoom and the hook, SAHI's shift, the
  tool's scoring) must bring them back onto the GT boxes.
"""
import json
import os.path as osp
import subprocess
import sys
from typing import Dict, List

import cv2
import numpy as np
import pytest
import torch

pytest.importorskip('sahi')  # the optional extra

from mmdet.models.detectors import BaseDetector  # noqa: E402
from mmdet.registry import MODELS  # noqa: E402
from mmdet.structures import DetDataSample  # noqa: E402
from mmengine.config import Config  # noqa: E402
from mmengine.runner import Runner  # noqa: E402
from mmengine.structures import InstanceData  # noqa: E402
from sahi.predict import get_prediction, get_sliced_prediction  # noqa: E402
from tiny_configs import TEST_META_KEYS, tiny_detector_cfg  # noqa: E402
from tiny_data import CLASSES  # noqa: E402
from zoom_helpers import build_detector, first_batch, zoomdet_cfg  # noqa: E402

import zoomdet_mm  # noqa: E402
from zoomdet_mm.apis.sahi import (ZoomDetSahiModel,  # noqa: E402
                                  predictions_to_arrays)

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
SLICE_W, SLICE_H, OVERLAP = 64, 48, 0.25  # a 96 x 128 image: 3 x 3 slices
RED_THRESHOLD = 140.0
# The worst and the median GT box's best IoU with a prediction. A threshold
# on a resampled JPEG loses the thin tips of small blobs (one swimmer of 9
# px shrinks to IoU 0.54 under the zoom); a wrong shift or scale gives 0.
MIN_IOU = {'oracle_plain': 0.8, 'oracle_zoom': 0.5}
MEDIAN_IOU = 0.85


@MODELS.register_module(force=True)
class ColourOracle(BaseDetector):
    """Boxes every red blob of the canvas (see the module docstring).

    ``predict`` returns ``xyxy`` boxes around each 8-connected blob of
    canvas pixels with R > 140 (pixel ``i`` covers ``[i, i + 1)``), divided
    by ``scale_factor`` like a head's ``rescale``; the label is read from
    the blob's mean green (boat white, swimmer orange, buoy red), the score
    grows with the blob's area so that no two scores tie.
    """

    def __init__(self, data_preprocessor: dict = None,
                 backbone: dict = None, init_cfg: dict = None) -> None:
        # ``backbone`` is unused: mmdet's init_detector reads the key.
        super().__init__(data_preprocessor=data_preprocessor,
                         init_cfg=init_cfg)

    def predict(self, batch_inputs: torch.Tensor,
                batch_data_samples: List[DetDataSample],
                rescale: bool = True) -> List[DetDataSample]:
        pre = self.data_preprocessor
        pixels = batch_inputs * pre.std + pre.mean  # (B, 3, H, W)
        red, green = (0, 1) if pre._channel_conversion else (2, 1)
        self.canvas_boxes = []  # what the zoom made of them, for the tests
        for image, sample in zip(pixels, batch_data_samples):
            h, w = sample.img_shape[:2]
            r = image[red, :h, :w].cpu().numpy()
            g = image[green, :h, :w].cpu().numpy()
            count, blobs, stats, _ = cv2.connectedComponentsWithStats(
                (r > RED_THRESHOLD).astype(np.uint8), connectivity=8)
            boxes, scores, labels = [], [], []
            for k in range(1, count):
                x, y, bw, bh, area = stats[k]
                boxes.append([x, y, x + bw, y + bh])
                scores.append(area / (area + 100.0))
                mean_g = float(g[blobs == k].mean())
                labels.append(1 if mean_g > 180 else 2 if mean_g < 75 else 0)
            boxes = torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4)
            self.canvas_boxes.append(boxes.numpy().copy())
            if rescale:
                sx, sy = sample.scale_factor
                boxes = boxes / boxes.new_tensor([sx, sy, sx, sy])
            sample.pred_instances = InstanceData(
                bboxes=boxes, scores=torch.tensor(scores).float(),
                labels=torch.tensor(labels, dtype=torch.long))
        return batch_data_samples

    def loss(self, *args, **kwargs):
        raise NotImplementedError('ColourOracle does not train')

    def _forward(self, *args, **kwargs):
        raise NotImplementedError

    def extract_feat(self, *args, **kwargs):
        raise NotImplementedError


def _save(model: torch.nn.Module, path: str) -> str:
    torch.save({'state_dict': model.state_dict(),
                'meta': {'dataset_meta': {'classes': CLASSES}}}, path)
    return path


def _oracle_cfg(tiny_coco: dict, work_dir: str, zoom: bool) -> Config:
    """The tiny FCOS config with ``ColourOracle`` as the model (its data
    preprocessor kept: caffe mean, std 1, BGR); ``zoom``: a ZoomDet
    preprocessor with a separable field and a ``ZoomResize`` test
    pipeline."""
    if zoom:
        cfg = zoomdet_cfg('fcos', tiny_coco, work_dir, field='separable')
    else:
        cfg = tiny_detector_cfg('fcos', tiny_coco, work_dir)
    cfg.model = dict(type='ColourOracle', backbone=dict(),
                     data_preprocessor=cfg.model.data_preprocessor)
    if zoom:
        pipeline = [
            dict(type='LoadImageFromFile'),
            dict(type='ZoomResize', scale=(128, 96), keep_ratio=True),
            dict(type='LoadAnnotations', with_bbox=True),
            dict(type='PackDetInputs',
                 meta_keys=TEST_META_KEYS + ('zoom_canvas_shape', )),
        ]
        for split in ('val', 'test'):
            cfg[f'{split}_dataloader'].dataset.pipeline = pipeline
    return cfg


def _perturb_offsets(model: torch.nn.Module, cfg: Config,
                     rms: float = 1.0) -> None:
    """Random OffsetNet output weights, scaled so that its raw output on
    the first test image has ``rms``: with ``field='separable'``, sampling
    densities of about 1/2x..2x along each axis, a zoom that moves boxes
    by several pixels but can neither fold nor shear."""
    pre = model.data_preprocessor
    conv = pre.zoom_generator.offset_net.offset_conv
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        conv.weight.normal_(0.0, 1.0, generator=generator)
    seen: List[torch.Tensor] = []
    probe = pre.zoom_generator.offset_net.register_forward_hook(
        lambda module, args, out: seen.append(out))
    zoomdet_mm.attach(model)
    try:
        with torch.no_grad():
            pre(first_batch(cfg, 'test', batch_size=1), False)
    finally:
        probe.remove()
        zoomdet_mm.detach(model)
    with torch.no_grad():
        conv.weight.mul_(rms / seen[0].pow(2).mean().sqrt())


@pytest.fixture(scope='module')
def files(tiny_coco: dict, tmp_path_factory: pytest.TempPathFactory
          ) -> Dict[str, str]:
    """Config files and checkpoints: the tiny FCOS (plain and ZoomDet, the
    same detector weights, zero offsets) and the oracle (plain, and ZoomDet
    with a perturbed OffsetNet: a non-uniform zoom)."""
    root = tmp_path_factory.mktemp('sahi')
    out: Dict[str, str] = {}
    zoom_cfg = zoomdet_cfg('fcos', tiny_coco, str(root / 'work'))
    zoom = build_detector(zoom_cfg)
    plain_cfg = tiny_detector_cfg('fcos', tiny_coco, str(root / 'work'))
    plain = build_detector(plain_cfg)
    plain.load_state_dict(
        {k: v for k, v in zoom.state_dict().items()
         if not k.startswith('data_preprocessor.')})
    for name, cfg, model in (('fcos_zoom', zoom_cfg, zoom),
                             ('fcos_plain', plain_cfg, plain)):
        cfg.dump(str(root / f'{name}.py'))
        out[name] = str(root / f'{name}.py')
        out[f'{name}_ckpt'] = _save(model, str(root / f'{name}.pth'))
    for name, zoomed in (('oracle_plain', False), ('oracle_zoom', True)):
        cfg = _oracle_cfg(tiny_coco, str(root / 'work'), zoomed)
        model = build_detector(cfg)
        if zoomed:
            _perturb_offsets(model, cfg)
        cfg.dump(str(root / f'{name}.py'))
        out[name] = str(root / f'{name}.py')
        out[f'{name}_ckpt'] = _save(model, str(root / f'{name}.pth'))
    return out


def _sahi_model(files: Dict[str, str], name: str) -> ZoomDetSahiModel:
    return ZoomDetSahiModel(config_path=files[name],
                            model_path=files[f'{name}_ckpt'], device='cpu',
                            confidence_threshold=0.0)


def _image(tiny_coco: dict, index: int) -> np.ndarray:
    """Image ``index`` of the tiny set, (H, W, 3) RGB as SAHI passes it."""
    name = f'{index:04d}.{"jpg" if index % 2 == 0 else "png"}'
    bgr = cv2.imread(osp.join(tiny_coco['data_root'], 'images', name))
    return np.ascontiguousarray(bgr[:, :, ::-1])


def _gt(tiny_coco: dict, index: int) -> Dict[str, np.ndarray]:
    """GT of image ``index``: ``xyxy`` boxes and labels 0..2."""
    with open(osp.join(tiny_coco['data_root'], tiny_coco['ann_file'])) as f:
        anns = [a for a in json.load(f)['annotations']
                if a['image_id'] == index + 1]
    boxes = np.array([a['bbox'] for a in anns], np.float32)
    boxes[:, 2:] += boxes[:, :2]
    return dict(bboxes=boxes,
                labels=np.array([a['category_id'] - 1 for a in anns]))


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) IoU of ``xyxy`` boxes."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area = lambda x: np.prod(x[:, 2:] - x[:, :2], axis=1)  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None] - inter)


def _sliced(model: ZoomDetSahiModel, image: np.ndarray, **kwargs):
    settings = dict(slice_height=SLICE_H, slice_width=SLICE_W,
                    overlap_height_ratio=OVERLAP,
                    overlap_width_ratio=OVERLAP, postprocess_type='NMS',
                    postprocess_match_metric='IOU', verbose=0,
                    force_postprocess_type=True)
    settings.update(kwargs)
    result = get_sliced_prediction(image, model, **settings)
    return predictions_to_arrays(result.object_prediction_list)


# ----------------------------------------------------------------------
# (a) zero offsets: the plain detector's sliced prediction
# ----------------------------------------------------------------------
@pytest.mark.parametrize('merge', ['NMS', 'GREEDYNMM'])
def test_zero_offsets_sliced_prediction_is_the_plain_models(
        files, tiny_coco, merge):
    """Same detector weights; the ZoomDet one zooms with a fresh (zero)
    OffsetNet onto a canvas of the source's size. 9 slices + the full
    pass, merged: the same boxes, scores and labels, box for box."""
    zoom = _sahi_model(files, 'fcos_zoom')
    plain = _sahi_model(files, 'fcos_plain')
    assert zoom.model.data_preprocessor.hook_attached
    image = _image(tiny_coco, 1)
    got = _sliced(zoom, image, postprocess_type=merge)
    want = _sliced(plain, image, postprocess_type=merge)
    assert zoom.num_forward_passes == plain.num_forward_passes == 10
    assert len(want['scores']) > 50  # random weights, score_thr 0
    assert len(got['scores']) == len(want['scores'])
    # Order-free: each box has a twin (same label) within 1e-3 px, 1e-5.
    diff = np.abs(got['bboxes'][:, None] - want['bboxes'][None]).max(2)
    diff[got['labels'][:, None] != want['labels'][None]] = np.inf
    twin = diff.argmin(1)
    assert diff[np.arange(len(twin)), twin].max() < 1e-3
    assert len(set(twin.tolist())) == len(twin)
    np.testing.assert_allclose(got['scores'], want['scores'][twin],
                               atol=1e-5)
    # The slices did add boxes that the full pass alone has not.
    full = predictions_to_arrays(get_prediction(image, plain)
                                 .object_prediction_list)
    assert len(want['scores']) > len(full['scores'])


# ----------------------------------------------------------------------
# (b) boxes in original-image pixels
# ----------------------------------------------------------------------
@pytest.mark.parametrize('name', ['oracle_plain', 'oracle_zoom'])
def test_full_image_boxes_are_the_gt(files, tiny_coco, name):
    """One pass on the whole image (canvas = image for the plain oracle,
    a non-uniform zoom of it for the ZoomDet one) finds every GT box."""
    model = _sahi_model(files, name)
    moved, ious = 0.0, []
    for index in range(4):
        pred = predictions_to_arrays(get_prediction(
            _image(tiny_coco, index), model).object_prediction_list)
        gt = _gt(tiny_coco, index)
        iou = _iou(gt['bboxes'], pred['bboxes'])
        best = iou.argmax(1)
        ious += iou.max(1).tolist()
        np.testing.assert_array_equal(pred['labels'][best], gt['labels'])
        # How far the canvas boxes are from the GT (for ZoomDet: the zoom).
        canvas = model.model.canvas_boxes[0]
        moved = max(moved, np.abs(canvas[_iou(gt['bboxes'], canvas)
                                         .argmax(1)] - gt['bboxes']).max())
    assert min(ious) > MIN_IOU[name] and np.median(ious) > MEDIAN_IOU
    if name == 'oracle_zoom':
        assert moved > 3  # the zoom moved boxes; the hook moved them back
    else:
        assert moved < 1.5


@pytest.mark.parametrize('name', ['oracle_plain', 'oracle_zoom'])
def test_sliced_boxes_come_back_in_image_pixels(files, tiny_coco, name):
    """Slices only (no full pass), each resized 2x onto the canvas (and
    zoomed non-uniformly by the ZoomDet oracle): every GT box is found at
    its place in the image, though 8 of the 9 slices start away from the
    origin; a missing shift, a box left in canvas pixels or a shift
    applied twice misses them."""
    model = _sahi_model(files, name)
    ious: List[float] = []
    for index in range(4):
        image = _image(tiny_coco, index)
        pred = _sliced(model, image, perform_standard_pred=False)
        gt = _gt(tiny_coco, index)
        assert model.num_degenerate_boxes == 0
        h, w = image.shape[:2]
        assert (pred['bboxes'] >= 0).all()
        assert (pred['bboxes'][:, 2] <= w).all()
        assert (pred['bboxes'][:, 3] <= h).all()
        ious += _iou(gt['bboxes'], pred['bboxes']).max(1).tolist()
    assert model.num_forward_passes == 4 * 9
    assert len(ious) > 10
    assert min(ious) > MIN_IOU[name] and np.median(ious) > MEDIAN_IOU


def test_one_slice_is_its_crop_shifted(files, tiny_coco):
    """The shift each prediction carries is the slice's offset: the ZoomDet
    oracle on a crop at (x, y), given that shift, returns the crop's boxes
    + (x, y) once SAHI shifts them, and the GT box inside the crop."""
    model = _sahi_model(files, 'oracle_zoom')
    image = _image(tiny_coco, 2)
    x, y = 48, 36
    crop = np.ascontiguousarray(image[y:y + SLICE_H, x:x + SLICE_W])
    local = predictions_to_arrays(get_prediction(crop, model)
                                  .object_prediction_list)
    shifted = predictions_to_arrays([
        p.get_shifted_object_prediction() for p in get_prediction(
            crop, model, shift_amount=[x, y],
            full_shape=list(image.shape[:2])).object_prediction_list])
    assert len(local['scores']) > 0
    np.testing.assert_allclose(shifted['bboxes'],
                               local['bboxes'] + [x, y, x, y], atol=1e-4)
    gt = _gt(tiny_coco, 2)['bboxes']
    inside = ((gt[:, :2] >= [x, y]) & (gt[:, 2:] <= [x + SLICE_W,
                                                    y + SLICE_H])).all(1)
    assert inside.any()
    assert _iou(gt[inside], shifted['bboxes']).max(1).min() > 0.75


def test_batched_slices_give_the_one_by_one_prediction(files, tiny_coco):
    """SAHI's ``batch_size`` goes through the base class' deferred batch
    path (one ``perform_inference`` per slice, each with its own shift)."""
    model = _sahi_model(files, 'oracle_zoom')
    image = _image(tiny_coco, 3)
    one = _sliced(model, image, batch_size=1)
    batched = _sliced(model, image, batch_size=4)
    assert len(one['scores']) > 0
    for key in ('bboxes', 'scores', 'labels'):
        np.testing.assert_array_equal(batched[key], one[key])


# ----------------------------------------------------------------------
# (c) the tool
# ----------------------------------------------------------------------
def _tool():
    sys.path.insert(0, osp.join(REPO, 'tools', 'analysis'))
    try:
        import sliced_eval
    finally:
        sys.path.pop(0)
    return sliced_eval


def _run_tool(files, tiny_coco, tmp_path, name, *extra) -> dict:
    out = str(tmp_path / f'{name}.json')
    _tool().main([
        files[name], files[f'{name}_ckpt'],
        '--ann', osp.join(tiny_coco['data_root'], tiny_coco['ann_file']),
        '--img-dir', osp.join(tiny_coco['data_root'], 'images'),
        '--out', out, *extra])
    with open(out) as f:
        return json.load(f)


def test_tool_no_slice_gives_mmdet_test_numbers(files, tiny_coco,
                                                tmp_path):
    """--no-slice: one pass per image, and CocoMetric's numbers of mmdet's
    own test loop on the same model (labels, boxes and image ids reach
    the metric as tools/test.py gives them)."""
    name = 'oracle_zoom'
    result = _run_tool(files, tiny_coco, tmp_path, name, '--no-slice')
    assert result['images'] == 4
    assert result['forward_passes_per_image'] == 1.0
    assert result['settings']['mode'] == 'full'
    cfg = Config.fromfile(files[name])
    cfg.work_dir = str(tmp_path / 'runner')
    cfg.load_from = files[f'{name}_ckpt']
    want = Runner.from_cfg(cfg).test()
    metrics = result['metrics']
    for key in ('bbox_mAP', 'bbox_mAP_50', 'bbox_mAP_75', 'bbox_mAP_s'):
        assert metrics[f'coco/{key}'] == pytest.approx(want[f'coco/{key}'],
                                                       abs=1e-6)
    assert metrics['coco/bbox_mAP_50'] > 0.9  # the oracle finds them
    assert metrics['dense/AP50'] > 0.9
    for key in ('AP', 'AP75', 'AP_vt', 'AP_t', 'AP_s', 'AP_m', 'AR@500'):
        assert f'dense/{key}' in metrics


def test_tool_sliced_run_writes_its_json(files, tiny_coco, tmp_path):
    result = _run_tool(files, tiny_coco, tmp_path, 'oracle_plain',
                       '--slice', str(SLICE_W), str(SLICE_H), '--overlap',
                       str(OVERLAP), '--merge', 'nmm', '--match-metric',
                       'ios', '--match-threshold', '0.5', '--max-images',
                       '3', '--max-dets', '1', '10', '100', '300')
    assert result['images'] == 3
    assert result['forward_passes_per_image'] == 10.0  # 9 slices + full
    assert result['forward_passes'] == 30
    assert result['ms_per_image'] > 0
    assert result['settings'] == dict(
        mode='sliced', slice=[SLICE_W, SLICE_H], overlap=OVERLAP,
        full_pass=True, merge='nmm', match_metric='ios', match_threshold=0.5,
        class_agnostic=False, score_thr=0.0, max_dets=[1, 10, 100, 300],
        cfg_options=None)
    metrics = result['metrics']
    assert 'dense/AR@300' in metrics and 'coco/bbox_mAP' in metrics
    # NMM by intersection over the smaller box merges each object's
    # partial slice boxes into one: AP50 stays near 1.
    assert metrics['dense/AP50'] > 0.9
    no_full = _run_tool(files, tiny_coco, tmp_path, 'oracle_plain',
                        '--slice', str(SLICE_W), str(SLICE_H),
                        '--no-full-pass', '--max-images', '1')
    assert no_full['forward_passes_per_image'] == 9.0


def test_tool_needs_a_slice_or_no_slice(capsys):
    tool = _tool()
    for argv in (['c.py', 'k.pth', '--ann', 'a', '--img-dir', 'i', '--out',
                  'o'],
                 ['c.py', 'k.pth', '--ann', 'a', '--img-dir', 'i', '--out',
                  'o', '--no-slice', '--slice', '8', '8']):
        with pytest.raises(SystemExit):
            tool.parse_args(argv)
    assert '--no-slice' in capsys.readouterr().err


# ----------------------------------------------------------------------
# the optional import
# ----------------------------------------------------------------------
def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', code], capture_output=True,
                          text=True, timeout=300, cwd=REPO)


def test_import_zoomdet_mm_does_not_import_sahi():
    proc = _python('import sys, zoomdet_mm, zoomdet_mm.apis\n'
                   "print('sahi' in sys.modules)")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == 'False'


def test_without_sahi_the_import_error_names_the_extra():
    # sys.modules[name] = None makes `import name` raise ImportError.
    proc = _python("import sys\nsys.modules['sahi'] = None\n"
                   'import zoomdet_mm\n'
                   'try:\n    import zoomdet_mm.apis.sahi\n'
                   'except ImportError as e:\n    print(e)\n')
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'pip install -e .[sahi]' in proc.stdout
