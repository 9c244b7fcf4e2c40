"""Sliced inference (SAHI) over a COCO-format set, scored and timed: the
options and the run of ``tools/analysis/sliced_eval.py``, which
``tools/analysis/sliced_benchmark.py`` runs too.

:func:`parse_args` reads that tool's command line (its ``--help`` says what
each option does); :func:`run` predicts every image (sliced, or one
full-image pass with ``--no-slice``), scores the predictions with
``DenseCocoMetric`` and ``CocoMetric`` and times them.
"""
import argparse
import os.path as osp
import statistics
import time
from typing import Dict, List, Optional, Sequence

import mmcv
import numpy as np
import torch
from mmdet.datasets.api_wrappers import COCO
from mmdet.evaluation.metrics import CocoMetric
from mmengine.config import DictAction
from mmengine.utils import ProgressBar

from ..evaluation import DenseCocoMetric

# SAHI's names of its merges; match metrics are IOU / IOS.
MERGES = {'nms': 'NMS', 'nmm': 'NMM', 'greedynmm': 'GREEDYNMM'}


def parse_args(argv: Optional[Sequence[str]] = None,
               description: Optional[str] = None) -> argparse.Namespace:
    """The options of ``tools/analysis/sliced_eval.py`` (``argv``:
    ``sys.argv[1:]`` when ``None``), checked; ``description`` heads the
    ``--help``."""
    parser = argparse.ArgumentParser(
        description=description or 'Sliced inference (SAHI) over a '
        'COCO-format set, scored and timed.',
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('config', help='mmdet config file')
    parser.add_argument('checkpoint', help='checkpoint file')
    parser.add_argument('--ann', required=True, help='COCO annotation json')
    parser.add_argument('--img-dir', required=True,
                        help='folder that file_name entries are relative to')
    parser.add_argument('--slice', type=int, nargs=2, metavar=('W', 'H'),
                        help='slice width and height in image pixels')
    parser.add_argument('--overlap', type=float, default=0.2,
                        help='overlap of neighbouring slices, a fraction of '
                        'the slice size (both axes)')
    parser.add_argument('--full-pass', action=argparse.BooleanOptionalAction,
                        default=True,
                        help='add a full-image pass to the slices (SAHI\'s '
                        'perform_standard_pred)')
    parser.add_argument('--no-slice', action='store_true',
                        help='one full-image pass per image, no merge')
    parser.add_argument('--merge', choices=sorted(MERGES), default='nms',
                        help='how overlapping slice predictions are merged')
    parser.add_argument('--match-metric', choices=('iou', 'ios'),
                        default='iou',
                        help='overlap measure of the merge (ios: '
                        'intersection over the smaller box)')
    parser.add_argument('--match-threshold', type=float, default=0.5,
                        help='boxes overlapping more than this are merged')
    parser.add_argument('--class-agnostic', action='store_true',
                        help='merge boxes of different classes too')
    parser.add_argument('--score-thr', type=float, default=0.0,
                        help='drop predictions below this score before the '
                        'merge (the model\'s own test_cfg.score_thr also '
                        'applies)')
    parser.add_argument('--max-dets', type=int, nargs='+',
                        default=[1, 10, 100, 500],
                        help='DenseCocoMetric budgets; the largest caps the '
                        'boxes kept per image')
    parser.add_argument('--max-images', type=int,
                        help='score only the first N images (by id)')
    parser.add_argument('--device', default='cpu')
    parser.add_argument('--cfg-options', nargs='+', action=DictAction,
                        help='config overrides, e.g. '
                        'model.test_cfg.max_per_img=500')
    parser.add_argument('--out', required=True, help='output JSON')
    args = parser.parse_args(argv)
    if args.no_slice == (args.slice is not None):
        parser.error('give --slice W H, or --no-slice')
    if not 0 <= args.overlap < 1:
        parser.error('--overlap must be in [0, 1)')
    return args


def read_rgb(path: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB, decoded as mmdet's ``LoadImageFromFile``
    decodes (cv2), so a ``--no-slice`` pass sees tools/test.py's pixels."""
    bgr = mmcv.imread(path, flag='color', channel_order='bgr',
                      backend='cv2')
    if bgr is None:
        raise FileNotFoundError(path)
    return np.ascontiguousarray(bgr[:, :, ::-1])


def predict_image(model, image: np.ndarray, args: argparse.Namespace
                  ) -> list:
    """SAHI ``ObjectPrediction`` list for one (H, W, 3) RGB image, merged
    and shifted to its pixels."""
    from sahi.predict import get_prediction, get_sliced_prediction
    if args.no_slice:
        return get_prediction(image, model).object_prediction_list
    width, height = args.slice
    return get_sliced_prediction(
        image, model, slice_height=height, slice_width=width,
        overlap_height_ratio=args.overlap, overlap_width_ratio=args.overlap,
        perform_standard_pred=args.full_pass,
        postprocess_type=MERGES[args.merge],
        postprocess_match_metric=args.match_metric.upper(),
        postprocess_match_threshold=args.match_threshold,
        postprocess_class_agnostic=args.class_agnostic, verbose=0,
        # keep the merge asked for even below SAHI's 0.1 score switch
        force_postprocess_type=True).object_prediction_list


def build_metrics(args: argparse.Namespace, classes: Sequence[str],
                  img_ids: List[int]) -> list:
    """``DenseCocoMetric`` and ``CocoMetric`` on ``--ann``, scoring only
    ``img_ids``; labels index ``classes`` (mmdet's CocoDataset order)."""
    dense = DenseCocoMetric(ann_file=args.ann, max_dets=args.max_dets)
    coco = CocoMetric(ann_file=args.ann, metric='bbox')
    for metric in (dense, coco):
        metric.dataset_meta = dict(classes=tuple(classes))
        # --max-images: unscored images must not count as missed GT
        metric.img_ids = list(img_ids)
    return [dense, coco]


def check_classes(coco: COCO, classes: Sequence[str]) -> None:
    """The metrics map label ``i`` to the category named ``classes[i]``:
    every class must be one."""
    names = sorted(c['name'] for c in coco.dataset['categories'])
    missing = [c for c in classes if c not in names]
    if missing:
        raise ValueError(f'the model\'s classes {missing} are not '
                         f'categories of the annotation file ({names})')


def run(args: argparse.Namespace) -> Dict[str, object]:
    """Predict, score and time; returns what is written to ``--out``."""
    from .sahi import ZoomDetSahiModel, predictions_to_arrays
    model = ZoomDetSahiModel(
        config_path=args.config, model_path=args.checkpoint,
        device=args.device, confidence_threshold=args.score_thr,
        cfg_options=args.cfg_options)
    classes = model.category_names
    coco = COCO(args.ann)
    check_classes(coco, classes)
    img_ids = sorted(coco.get_img_ids())
    if args.max_images is not None:
        img_ids = img_ids[:args.max_images]
    metrics = build_metrics(args, classes, img_ids)
    keep = max(args.max_dets)
    passes: List[int] = []
    seconds: List[float] = []
    detections: List[int] = []
    progress = ProgressBar(len(img_ids))
    for img_id in img_ids:
        info = coco.load_imgs([img_id])[0]
        before = model.num_forward_passes
        start = time.perf_counter()
        image = read_rgb(osp.join(args.img_dir, info['file_name']))
        pred = predictions_to_arrays(predict_image(model, image, args))
        seconds.append(time.perf_counter() - start)
        passes.append(model.num_forward_passes - before)
        pred = {k: v[:keep] for k, v in pred.items()}  # sorted by score
        detections.append(len(pred['scores']))
        sample = dict(
            img_id=img_id, ori_shape=image.shape[:2],
            pred_instances={k: torch.from_numpy(v) for k, v in pred.items()})
        for metric in metrics:
            metric.process({}, [sample])
        progress.update()
    print()
    scores: Dict[str, float] = {}
    for metric in metrics:
        scores.update(metric.evaluate(len(img_ids)))
    settings = dict(
        mode='full' if args.no_slice else 'sliced',
        slice=None if args.no_slice else list(args.slice),
        overlap=None if args.no_slice else args.overlap,
        full_pass=None if args.no_slice else args.full_pass,
        merge=None if args.no_slice else args.merge,
        match_metric=None if args.no_slice else args.match_metric,
        match_threshold=None if args.no_slice else args.match_threshold,
        class_agnostic=None if args.no_slice else args.class_agnostic,
        score_thr=args.score_thr, max_dets=list(args.max_dets),
        cfg_options=args.cfg_options)
    return dict(
        config=args.config, checkpoint=args.checkpoint, ann=args.ann,
        device=args.device, settings=settings, images=len(img_ids),
        forward_passes_per_image=statistics.fmean(passes) if passes else 0.0,
        forward_passes=int(sum(passes)),
        ms_per_image=1e3 * statistics.fmean(seconds) if seconds else 0.0,
        ms_per_image_median=1e3 * statistics.median(seconds)
        if seconds else 0.0,
        detections_per_image=statistics.fmean(detections)
        if detections else 0.0,
        degenerate_boxes_dropped=model.num_degenerate_boxes,
        metrics={k: float(v) for k, v in scores.items()})
