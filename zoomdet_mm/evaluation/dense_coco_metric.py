"""DenseCocoMetric: COCO box AP for dense scenes of tiny objects."""
import os.path as osp
import tempfile
from collections import OrderedDict
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from mmdet.datasets.api_wrappers import COCO, COCOeval
from mmdet.evaluation.metrics import CocoMetric
from mmdet.registry import METRICS
from mmengine.fileio import load
from mmengine.logging import MMLogger

#: AI-TOD's area ranges (Wang et al., 2021), in original-image pixels^2:
#: very tiny < 8^2, tiny 8^2-16^2, small 16^2-32^2, medium >= 32^2.
AI_TOD_RANGES: Tuple[Tuple[str, float, float], ...] = (
    ('vt', 0.0, 8.0**2), ('t', 8.0**2, 16.0**2), ('s', 16.0**2, 32.0**2),
    ('m', 32.0**2, 1e10))
#: COCO's own ranges, as pycocotools' Params defines them.
COCO_RANGES: Tuple[Tuple[str, float, float], ...] = (
    ('s', 0.0, 32.0**2), ('m', 32.0**2, 96.0**2), ('l', 96.0**2, 1e10))
#: The VisDrone toolkit's detection budgets.
VISDRONE_MAX_DETS: Tuple[int, ...] = (1, 10, 100, 500)


@METRICS.register_module()
class DenseCocoMetric(CocoMetric):
    """Box AP / AR for scenes of many tiny objects, beside ``CocoMetric``.

    The matching is pycocotools' ``COCOeval`` (the reference: greedy by
    score, crowd GT boxes absorb the detections that fall on them, so
    detections inside VisDrone's ignored regions are not false positives)
    with its ``Params`` set to this metric's detection budgets and area
    ranges. The numbers are read from ``eval['precision']`` /
    ``eval['recall']`` rather than ``summarize()``, whose AP is fixed at
    ``maxDets = 100``.

    Reported (prefix ``dense``): ``AP``, ``AP50``, ``AP75`` at the largest
    budget; ``AP_<name>`` for each area range at that budget; ``AR@<n>``
    for every budget.

    Args:
        max_dets: detections per image; the largest is the AP budget
            (VisDrone's toolkit: 500) and caps each image's detections.
        area_ranges: ``(name, lo, hi)`` in original-image pixels^2, each
            closed ``[lo, hi]`` as in pycocotools; AI-TOD's by default.
        **kwargs: ``CocoMetric``'s arguments (``ann_file``, ``iou_thrs``,
            ``outfile_prefix``, ...). ``metric`` is ``'bbox'``.
    """

    default_prefix: Optional[str] = 'dense'

    def __init__(self,
                 max_dets: Sequence[int] = VISDRONE_MAX_DETS,
                 area_ranges: Sequence[Tuple[str, float, float]] =
                 AI_TOD_RANGES,
                 **kwargs) -> None:
        if kwargs.pop('metric', 'bbox') != 'bbox':
            raise ValueError("DenseCocoMetric evaluates boxes only: "
                             "metric must be 'bbox'")
        max_dets = sorted(int(m) for m in max_dets)
        if not max_dets or max_dets[0] < 1:
            raise ValueError(f'max_dets must be positive, got {max_dets}')
        names = [name for name, _, _ in area_ranges]
        if 'all' in names or len(set(names)) != len(names):
            raise ValueError('area range names must be unique and not '
                             f"'all', got {names}")
        for name, lo, hi in area_ranges:
            if not 0 <= lo < hi:
                raise ValueError(f'area range {name!r} needs 0 <= lo < hi, '
                                 f'got ({lo}, {hi})')
        super().__init__(metric='bbox', proposal_nums=max_dets, **kwargs)
        self.max_dets = max_dets
        self.area_ranges = [(str(n), float(lo), float(hi))
                            for n, lo, hi in area_ranges]

    def evaluate_coco(self, coco_gt: COCO, coco_dt: COCO) -> COCOeval:
        """``COCOeval`` run with this metric's budgets and ranges."""
        coco_eval = COCOeval(coco_gt, coco_dt, 'bbox')
        params = coco_eval.params
        params.catIds = self.cat_ids
        params.imgIds = self.img_ids
        params.iouThrs = self.iou_thrs
        params.maxDets = list(self.max_dets)
        params.areaRng = [[0.0, 1e10]] + [[lo, hi]
                                          for _, lo, hi in self.area_ranges]
        params.areaRngLbl = ['all'] + [n for n, _, _ in self.area_ranges]
        coco_eval.evaluate()
        coco_eval.accumulate()
        return coco_eval

    def summary(self, coco_eval: COCOeval) -> Dict[str, float]:
        """The reported numbers from an accumulated ``COCOeval`` (-1 where
        nothing is defined, as pycocotools)."""
        precision = coco_eval.eval['precision']  # (T, R, K, A, M)
        recall = coco_eval.eval['recall']  # (T, K, A, M)
        iou_thrs = np.asarray(coco_eval.params.iouThrs)

        def mean(values: np.ndarray) -> float:
            values = values[values > -1]
            return float(values.mean()) if values.size else -1.0

        def at_iou(thr: float) -> int:
            index = np.where(np.isclose(iou_thrs, thr))[0]
            return int(index[0]) if len(index) else -1

        out = OrderedDict(AP=mean(precision[:, :, :, 0, -1]))
        for name, thr in (('AP50', 0.5), ('AP75', 0.75)):
            t = at_iou(thr)
            out[name] = mean(precision[t, :, :, 0, -1]) if t >= 0 else -1.0
        for a, (name, _, _) in enumerate(self.area_ranges, start=1):
            out[f'AP_{name}'] = mean(precision[:, :, :, a, -1])
        for m, n in enumerate(self.max_dets):
            out[f'AR@{n}'] = mean(recall[:, :, 0, m])
        return out

    def compute_metrics(self, results: list) -> Dict[str, float]:
        logger: MMLogger = MMLogger.get_current_instance()
        gts, preds = zip(*results)
        tmp_dir = None
        if self.outfile_prefix is None:
            tmp_dir = tempfile.TemporaryDirectory()
            outfile_prefix = osp.join(tmp_dir.name, 'results')
        else:
            outfile_prefix = self.outfile_prefix
        if self._coco_api is None:
            self._coco_api = COCO(self.gt_to_coco_json(
                gt_dicts=gts, outfile_prefix=outfile_prefix))
        if self.cat_ids is None:
            self.cat_ids = self._coco_api.get_cat_ids(
                cat_names=self.dataset_meta['classes'])
        if self.img_ids is None:
            self.img_ids = self._coco_api.get_img_ids()
        result_files = self.results2json(preds, outfile_prefix)
        if self.format_only:
            return OrderedDict()
        predictions = load(result_files['bbox'])
        if not predictions:
            logger.error('DenseCocoMetric: no detections in the whole '
                         'dataset; every AP is 0')
            out = OrderedDict((k, 0.0) for k in self._names())
        else:
            coco_eval = self.evaluate_coco(self._coco_api,
                                           self._coco_api.loadRes(
                                               predictions))
            out = self.summary(coco_eval)
        logger.info('DenseCocoMetric: ' + ', '.join(
            f'{k} {v:.3f}' for k, v in out.items()))
        if tmp_dir is not None:
            tmp_dir.cleanup()
        return out

    def _names(self):
        return (['AP', 'AP50', 'AP75']
                + [f'AP_{n}' for n, _, _ in self.area_ranges]
                + [f'AR@{n}' for n in self.max_dets])
