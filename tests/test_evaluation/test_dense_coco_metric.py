"""DenseCocoMetric: pycocotools exactly for COCO's ranges at 100, a
brute-force COCO AP for > 100 tiny boxes per image at a budget of 500, and
crowd boxes (VisDrone's ignored regions) absorbing detections."""
import numpy as np
import pytest
from mmdet.datasets.api_wrappers import COCO, COCOeval
from mmdet.registry import METRICS

import zoomdet_mm  # noqa: F401  (registers the metric)
from zoomdet_mm.evaluation import AI_TOD_RANGES, COCO_RANGES


def coco(images, anns, cats=(1, )) -> COCO:
    api = COCO()
    api.dataset = dict(
        images=[dict(id=i, width=800, height=600) for i in images],
        categories=[dict(id=c, name=f'c{c}') for c in cats],
        annotations=[dict(id=k + 1, **a) for k, a in enumerate(anns)])
    api.createIndex()
    return api


def box_ann(image, xywh, cat=1, crowd=0):
    x, y, w, h = (float(v) for v in xywh)
    return dict(image_id=image, category_id=cat, bbox=[x, y, w, h],
                area=w * h, iscrowd=crowd)


def random_set(seed, images=4, per_image=60, cats=(1, 2)):
    """GT of all sizes and noisy detections (some missing, some false)."""
    rng = np.random.default_rng(seed)
    gts, dts = [], []
    for i in range(1, images + 1):
        for _ in range(per_image):
            side = float(np.exp(rng.uniform(np.log(3), np.log(150))))
            w, h = side * rng.uniform(0.6, 1.4), side * rng.uniform(0.6, 1.4)
            x, y = rng.uniform(0, 800 - w), rng.uniform(0, 600 - h)
            cat = int(rng.choice(cats))
            gts.append(box_ann(i, (x, y, w, h), cat))
            if rng.random() < 0.8:
                j = rng.normal(0, 0.05 * side, 4)
                dts.append(dict(image_id=i, category_id=cat,
                                bbox=[x + j[0], y + j[1], max(1, w + j[2]),
                                      max(1, h + j[3])],
                                score=float(rng.random())))
        for _ in range(per_image // 3):
            dts.append(dict(image_id=i, category_id=int(rng.choice(cats)),
                            bbox=[float(rng.uniform(0, 700)),
                                  float(rng.uniform(0, 500)),
                                  float(rng.uniform(3, 80)),
                                  float(rng.uniform(3, 80))],
                            score=float(rng.random())))
    return gts, dts


def metric(**kwargs):
    return METRICS.build(dict(type='DenseCocoMetric', **kwargs))


def run(m, gt_api, dts):
    m.cat_ids = sorted(gt_api.getCatIds())
    m.img_ids = sorted(gt_api.getImgIds())
    return m.summary(m.evaluate_coco(gt_api, gt_api.loadRes(dts)))


def test_coco_ranges_at_100_reproduce_pycocotools():
    gts, dts = random_set(0)
    gt_api = coco(range(1, 5), gts, cats=(1, 2))
    ours = run(metric(max_dets=(1, 10, 100), area_ranges=COCO_RANGES),
               gt_api, dts)
    ref = COCOeval(gt_api, gt_api.loadRes(dts), 'bbox')
    ref.evaluate()
    ref.accumulate()
    ref.summarize()
    want = dict(AP=ref.stats[0], AP50=ref.stats[1], AP75=ref.stats[2],
                AP_s=ref.stats[3], AP_m=ref.stats[4], AP_l=ref.stats[5],
                **{'AR@1': ref.stats[6], 'AR@10': ref.stats[7],
                   'AR@100': ref.stats[8]})
    assert ours == pytest.approx(want, abs=1e-12)
    assert 0.1 < ours['AP'] < 0.9


# ----------------------------------------------------------------------
# a brute-force COCO AP
# ----------------------------------------------------------------------
def iou(a, b):
    ax2, ay2, bx2, by2 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax2, bx2) - max(a[0], b[0]))
    ih = max(0.0, min(ay2, by2) - max(a[1], b[1]))
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def brute_force_ap(gts, dts, thr, max_det, lo, hi):
    """One class, no crowd: per image the top ``max_det`` detections by
    score, greedily matched to the unmatched GT of highest IoU >= thr; GT
    outside [lo, hi] and detections matched to them or, unmatched, outside
    [lo, hi] are ignored; precision made monotone, read at 101 recalls."""
    scored, positives = [], 0
    for image in sorted({g['image_id'] for g in gts}):
        g = [x for x in gts if x['image_id'] == image]
        ignored = [not lo <= x['area'] <= hi for x in g]
        positives += ignored.count(False)
        d = sorted((x for x in dts if x['image_id'] == image),
                   key=lambda x: -x['score'])[:max_det]
        taken = [False] * len(g)
        for det in d:
            best, best_iou = -1, min(thr, 1 - 1e-10)
            for k in sorted(range(len(g)), key=lambda k: ignored[k]):
                if taken[k]:
                    continue
                if best > -1 and not ignored[best] and ignored[k]:
                    break
                v = iou(det['bbox'], g[k]['bbox'])
                if v >= best_iou:
                    best, best_iou = k, v
            area = det['bbox'][2] * det['bbox'][3]
            if best > -1:
                taken[best] = True
                if not ignored[best]:
                    scored.append((det['score'], 1))
            elif lo <= area <= hi:
                scored.append((det['score'], 0))
    if positives == 0:
        return None
    scored.sort(key=lambda x: -x[0])
    tp = np.cumsum([t for _, t in scored])
    fp = np.cumsum([1 - t for _, t in scored])
    recall = tp / positives
    precision = tp / np.maximum(tp + fp, np.spacing(1))
    for k in range(len(precision) - 1, 0, -1):
        precision[k - 1] = max(precision[k - 1], precision[k])
    thresholds = np.linspace(0, 1, 101)
    at = np.searchsorted(recall, thresholds, side='left')
    return float(np.mean([precision[k] if k < len(precision) else 0.0
                          for k in at]))


def dense_tiny_set():
    """Two images of 150 tiny GT boxes (3-30 px) on a lattice, their
    detections jittered, 80 high-scoring false positives each: more than
    100 detections per image matter."""
    rng = np.random.default_rng(3)
    gts, dts = [], []
    for image in (1, 2):
        for k in range(150):
            side = float(rng.uniform(3, 30))
            x, y = 40.0 * (k % 19) + 5, 40.0 * (k // 19) + 5
            gts.append(box_ann(image, (x, y, side, side)))
            j = rng.normal(0, 0.12 * side, 2)
            dts.append(dict(image_id=image, category_id=1,
                            bbox=[x + j[0], y + j[1], side, side],
                            score=float(rng.uniform(0.0, 0.9))))
        for k in range(80):
            dts.append(dict(image_id=image, category_id=1,
                            bbox=[float(rng.uniform(0, 780)), 590.0, 8.0,
                                  8.0], score=float(rng.uniform(0.5, 1.0))))
    return gts, dts


def test_a_budget_of_500_and_tiny_ranges_equal_brute_force():
    gts, dts = dense_tiny_set()
    gt_api = coco((1, 2), gts)
    m = metric(max_dets=(1, 10, 100, 500), area_ranges=AI_TOD_RANGES)
    ours = run(m, gt_api, dts)
    thrs = np.linspace(0.5, 0.95, 10)
    want = np.mean([brute_force_ap(gts, dts, t, 500, 0, 1e10) for t in thrs])
    assert ours['AP'] == pytest.approx(want, abs=1e-9)
    assert ours['AP50'] == pytest.approx(
        brute_force_ap(gts, dts, 0.5, 500, 0, 1e10), abs=1e-9)
    for name, lo, hi in AI_TOD_RANGES:
        per_thr = [brute_force_ap(gts, dts, t, 500, lo, hi) for t in thrs]
        want = -1.0 if per_thr[0] is None else float(np.mean(per_thr))
        assert ours[f'AP_{name}'] == pytest.approx(want, abs=1e-9), name
    at_100 = run(metric(max_dets=(1, 10, 100)), gt_api, dts)
    assert at_100['AP'] == pytest.approx(np.mean(
        [brute_force_ap(gts, dts, t, 100, 0, 1e10) for t in thrs]),
        abs=1e-9)
    assert ours['AP'] > at_100['AP'] + 0.1  # the budget matters here
    assert ours['AR@500'] > ours['AR@100']


def test_detections_in_crowd_regions_are_not_false_positives():
    gts = [box_ann(1, (10, 10, 20, 20)), box_ann(1, (100, 100, 30, 30)),
           box_ann(1, (300, 300, 200, 100), crowd=1)]
    good = [dict(image_id=1, category_id=1, bbox=[10, 10, 20, 20],
                 score=0.5),
            dict(image_id=1, category_id=1, bbox=[100, 100, 30, 30],
                 score=0.4)]
    inside = [dict(image_id=1, category_id=1, bbox=[320 + 15 * k, 320, 10,
                                                    10], score=0.9)
              for k in range(5)]
    m = metric(max_dets=(100, ))
    clean = run(m, coco((1, ), gts), good)['AP']
    with_crowd = run(m, coco((1, ), gts), good + inside)['AP']
    without_crowd = run(m, coco((1, ), gts[:2]), good + inside)['AP']
    assert clean == pytest.approx(1.0)
    assert with_crowd == pytest.approx(clean)
    assert without_crowd < 0.5


def test_bad_settings_name_the_fix():
    with pytest.raises(ValueError, match='bbox'):
        metric(metric='segm')
    with pytest.raises(ValueError, match='positive'):
        metric(max_dets=(0, 100))
    with pytest.raises(ValueError, match='unique'):
        metric(area_ranges=(('s', 0, 10), ('s', 10, 20)))
    with pytest.raises(ValueError, match='lo < hi'):
        metric(area_ranges=(('s', 10, 5), ))


def test_through_the_runner_beside_coco_metric(tiny_coco, tmp_path):
    """In a config beside CocoMetric: its keys under 'dense/'; at the COCO
    budget of 100 and COCO's ranges, its AP is CocoMetric's."""
    from mmengine.runner import Runner
    from tiny_configs import tiny_detector_cfg
    cfg = tiny_detector_cfg('retinanet', tiny_coco, str(tmp_path))
    ann = cfg.val_evaluator['ann_file']
    cfg.val_evaluator = [cfg.val_evaluator,
                         dict(type='DenseCocoMetric', ann_file=ann),
                         dict(type='DenseCocoMetric', ann_file=ann,
                              max_dets=(1, 10, 100), area_ranges=COCO_RANGES,
                              prefix='dense100')]
    out = Runner.from_cfg(cfg).val()
    for key in ('AP', 'AP50', 'AP75', 'AP_vt', 'AP_t', 'AP_s', 'AP_m',
                'AR@1', 'AR@10', 'AR@100', 'AR@500'):
        assert f'dense/{key}' in out
    assert out['dense100/AP'] == pytest.approx(out['coco/bbox_mAP'],
                                               abs=5e-4)
    assert out['dense100/AP_s'] == pytest.approx(out['coco/bbox_mAP_s'],
                                                 abs=5e-4) or \
        out['coco/bbox_mAP_s'] < 0
