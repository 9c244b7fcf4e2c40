"""FOVEA's original-space training for Faster R-CNN: ``FoveaRPNHead`` and
``FoveaRoIHead``, bound to each sample's grid by the box-warp hook as
``LZUBackbone`` and ``FoveaFCOSHead`` are."""
import copy
import functools
import math

import pytest
import torch
import torch.nn as nn
from mmengine.config import ConfigDict
from mmengine.hooks import Hook
from mmengine.runner import Runner
from mmengine.structures import InstanceData
from zoom_helpers import build_detector, first_batch, zoomdet_cfg

import zoomdet_mm
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import bbox_overlaps
from mmdet.utils import register_all_modules
from tiny_configs import tiny_detector_cfg, tiny_model
from zoomdet_mm.engine.box_warp import grid_bound_modules
from zoomdet_mm.models import FoveaRoIHead, FoveaRPNHead
from zoomdet_mm.models.utils.uniform_canvas import to_uniform_boxes, to_zoomed_boxes
from zoomdet_mm.structures import ZoomGrid, attraction

H, W = 64, 96          # zoomed (= uniform) canvas
SRC = (80, 144)        # the non-uniform grids' source
STRIDES = (4, 8, 16, 32, 64)
CHANNELS = 16
NUM_CLASSES = 3
# FOVEA's regression: decoded boxes, an IoU-type loss (plain and FOVEA)
RPN_IOU = dict(reg_decoded_bbox=True,
               loss_bbox=dict(type='GIoULoss', loss_weight=1.0))
RCNN_IOU = dict(reg_decoded_bbox=True,
                loss_bbox=dict(type='GIoULoss', loss_weight=1.0))


@functools.lru_cache()
def _tiny_model() -> ConfigDict:
    return tiny_model('faster_rcnn', NUM_CLASSES)


def rpn_cfg(kind: str, **kwargs) -> ConfigDict:
    """The tiny Faster R-CNN's RPN head, with its train / test configs as
    the detector gives them, regressing decoded boxes."""
    model = copy.deepcopy(_tiny_model())
    cfg = model.rpn_head
    cfg.update(type=kind, train_cfg=model.train_cfg.rpn,
               test_cfg=model.test_cfg.rpn, **RPN_IOU, **kwargs)
    return cfg


def roi_cfg(kind: str) -> ConfigDict:
    model = copy.deepcopy(_tiny_model())
    cfg = model.roi_head
    cfg.update(type=kind, train_cfg=model.train_cfg.rcnn,
               test_cfg=model.test_cfg.rcnn)
    cfg.bbox_head.update(**RCNN_IOU)
    return cfg


def build_pair(plain_cfg: ConfigDict, fovea_cfg: ConfigDict, seed: int = 0):
    register_all_modules()
    torch.manual_seed(seed)
    plain = MODELS.build(plain_cfg)
    plain.init_weights()
    fovea = MODELS.build(fovea_cfg)
    fovea.load_state_dict(plain.state_dict())
    return plain, fovea


def rpn_pair(**kwargs):
    return build_pair(rpn_cfg('RPNHead'), rpn_cfg('FoveaRPNHead', **kwargs))


def roi_pair():
    return build_pair(roi_cfg('StandardRoIHead'), roi_cfg('FoveaRoIHead'))


def features(seed: int = 0, batch: int = 2):
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.randn(batch, CHANNELS, math.ceil(H / s),
                             math.ceil(W / s), generator=g) for s in STRIDES)


# off the pixel lattice: no anchor ties for a GT's best IoU (mmdet's
# low-quality matching takes every tie, which a 1e-6 move would break)
GT_BOXES = [torch.tensor([[10.3, 8.6, 34.2, 32.9], [50.4, 20.2, 89.7, 60.1],
                          [36.6, 30.3, 58.1, 52.6]]),
            torch.tensor([[4.2, 4.7, 60.3, 40.4], [62.5, 10.4, 86.1, 34.3]])]


def gt_and_metas(batch: int = 2, rpn: bool = False, boxes=None):
    """GT in the uniform canvas (class 0 only for the RPN) and the canvas
    metainfo."""
    boxes = GT_BOXES if boxes is None else boxes
    gts = [InstanceData(bboxes=b.clone(),
                        labels=(torch.zeros(len(b), dtype=torch.long) if rpn
                                else torch.arange(len(b)) % NUM_CLASSES))
           for b in boxes[:batch]]
    metas = [dict(img_shape=(H, W), pad_shape=(H, W),
                  batch_input_shape=(H, W), scale_factor=(1.0, 1.0))
             for _ in range(batch)]
    return gts, metas


def anchor_gts(head):
    """RPN GT: a few jittered anchors (levels 0-1), each the unique best
    anchor of its GT (no anchor ties for a GT's best IoU: mmdet's
    low-quality matching takes every tie, which a 1e-6 move would break).
    """
    sizes = [(math.ceil(H / s), math.ceil(W / s)) for s in STRIDES]
    anchors = head.prior_generator.grid_priors(sizes, device='cpu')
    picks = [[(0, 5, 4, 1), (1, 3, 6, 0), (0, 10, 18, 2)],
             [(1, 4, 4, 1), (0, 6, 20, 1)]]
    jitter = torch.tensor([0.3, -0.4, 1.1, 0.6])
    boxes = []
    for image in picks:
        b = torch.stack([anchors[lvl][(row * sizes[lvl][1] + col) * 3 + r]
                         for lvl, row, col, r in image]) + jitter
        boxes.append(torch.stack([b[:, 0].clamp(0, W), b[:, 1].clamp(0, H),
                                  b[:, 2].clamp(0, W), b[:, 3].clamp(0, H)],
                                 1))
    return gt_and_metas(rpn=True, boxes=boxes)


def samples(gts, metas):
    out = []
    for gt, meta in zip(gts, metas):
        sample = DetDataSample(metainfo=meta)
        sample.gt_instances = gt
        out.append(sample)
    return out


def peaked_grid(cx, cy, src=SRC, saliency_grad=False):
    """Recasens' attraction of a Gaussian saliency peak (source fraction
    ``(cx, cy)``), canvas (H, W) from a source of ``src`` (s != 1)."""
    ys = torch.linspace(0, 1, 17)[:, None]
    xs = torch.linspace(0, 1, 25)[None]
    sal = 1 + 8 * torch.exp(-((xs - cx)**2 + (ys - cy)**2) / (2 * 0.1**2))
    sal = sal[None].requires_grad_(saliency_grad)
    grid = ZoomGrid.from_lattice(attraction(sal, 13.), src, (H, W))
    return grid, sal


def peaked_grids():
    return [peaked_grid(0.3, 0.4)[0], peaked_grid(0.7, 0.6)[0]]


def to_uniform_ref(grid, boxes):
    """u by ZoomGrid.to_source (clipped to the source) times s."""
    scale = torch.tensor([W / SRC[1], H / SRC[0]] * 2)
    return (grid.to_source([boxes])[0] * scale).float()


def bind(head, grids):
    head.hold_grids([(None, grids)])


def proposals_of(boxes_per_image):
    return [InstanceData(bboxes=b.clone(), scores=torch.ones(len(b)))
            for b in boxes_per_image]


def random_proposals(seed: int = 0, num: int = 30):
    """Per image, ``num`` random boxes in the canvas plus jittered GT."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for gt in GT_BOXES:
        xy = torch.rand(num, 2, generator=g) * torch.tensor([W - 8., H - 8.])
        wh = 4 + torch.rand(num, 2, generator=g) * 36
        rand = torch.cat([xy, (xy + wh).minimum(torch.tensor([W, H]))], 1)
        jit = gt + torch.randn(gt.shape, generator=g) * 2
        out.append(torch.cat([jit, rand]))
    return out


def param_grads(head, extra=None):
    grads = {n: p.grad.clone() for n, p in head.named_parameters()
             if p.grad is not None}
    grads.update(extra or {})
    return grads


def assert_same(got, want, exact, rtol=1e-5, atol=1e-6, msg=''):
    if exact:
        assert torch.equal(got, want), msg
    else:
        torch.testing.assert_close(got, want, rtol=rtol, atol=atol, msg=msg)


# ----------------------------------------------------------------------
# the RPN head alone
# ----------------------------------------------------------------------
def rpn_losses_grads(head, feats, gts, metas, seed=0):
    head.zero_grad(set_to_none=True)
    feats = [f.clone().requires_grad_(True) for f in feats]
    outs = head(feats)
    for level in outs[1]:
        level.retain_grad()
    torch.manual_seed(seed)  # the RandomSampler
    losses = head.loss_by_feat(*outs, gts, metas)
    sum(sum(v) for v in losses.values()).backward()
    grads = param_grads(head, {f'feat{i}': f.grad
                               for i, f in enumerate(feats)})
    return losses, grads, outs


@pytest.mark.parametrize('source', [(H, W), (2 * H, 3 * W)])
def test_uniform_grid_is_rpn(source):
    """A uniform grid: RPNHead's losses, gradients and proposals (same
    reg_decoded_bbox / GIoU loss); exactly where source == canvas (u is
    the identity), through the numerical map where the source is
    larger."""
    plain, fovea = rpn_pair()
    _, uniform = rpn_pair(proposal_space='uniform')
    feats = features()
    gts, metas = anchor_gts(plain)
    grids = ZoomGrid.uniform(source, (H, W), batch_size=2)
    bind(fovea, [grids[0], grids[1]])
    bind(uniform, [grids[0], grids[1]])
    exact = source == (H, W)
    want, want_grads, _ = rpn_losses_grads(plain, feats, gts, metas)
    got, got_grads, _ = rpn_losses_grads(fovea, feats, gts, metas)
    assert set(want) == set(got) == {'loss_rpn_cls', 'loss_rpn_bbox'}
    assert float(sum(want['loss_rpn_bbox']).detach()) > 0
    for key in want:
        assert len(got[key]) == len(want[key]) == len(STRIDES)
        for lvl, (g, w) in enumerate(zip(got[key], want[key])):
            assert_same(g, w, exact, msg=f'{key}[{lvl}]')
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        assert_same(got_grads[name], want_grads[name], exact, rtol=1e-4,
                    msg=name)
    for head in (plain, fovea, uniform):
        head.eval()
    with torch.no_grad():
        outs = plain(feats)
        want = plain.predict_by_feat(*outs, batch_img_metas=metas)
        got = fovea.predict_by_feat(*outs, batch_img_metas=metas)
        mapped = uniform.predict_by_feat(*outs, batch_img_metas=metas)
    assert all(len(w) > 0 for w in want)
    for w, g, m in zip(want, got, mapped):
        # zoomed proposals: RPNHead's, whatever the grid
        assert torch.equal(g.bboxes, w.bboxes)
        assert torch.equal(g.scores, w.scores)
        assert len(m) == len(w)
        assert_same(m.bboxes, w.bboxes, exact, atol=1e-4)
        assert_same(m.scores, w.scores, exact)


def test_rpn_assigns_mapped_anchors_to_the_uniform_gt():
    """A peaked zoom: the anchors are assigned at u(anchor) (both corners)
    against the uniform GT (an anchor whose image u(anchor) is a GT box is
    positive for it, IoU 1), the GIoU loss compares u of the decoded boxes
    with the GT boxes, and the gradient reaches the deltas (and the grid,
    when it has a graph)."""
    _, fovea = rpn_pair()
    feats = features()
    grids = peaked_grids()
    sizes = [f.shape[-2:] for f in feats]
    anchors = fovea.prior_generator.grid_priors(sizes, device='cpu')
    flat = torch.cat(anchors)
    # a GT box that is the uniform image of a zoomed anchor (level 1)
    k = len(anchors[0]) + 3 * (4 * 12 + 5) + 1
    made = to_uniform_boxes(grids[0], flat[k:k + 1]).float()
    boxes = [torch.cat([GT_BOXES[0][:2], made]), GT_BOXES[1]]
    gts, metas = gt_and_metas(rpn=True, boxes=boxes)

    # mapped anchors: ZoomGrid.to_source * s where inside the source
    for grid, mapped in zip(grids, fovea.mapped_anchors(
            grids, [anchors, anchors])):
        mapped = torch.cat(mapped)
        want = to_uniform_ref(grid, flat)
        inside = ((mapped[:, :2] > 0) & (mapped[:, 2:] < torch.tensor(
            [W, H]))).all(1)
        assert inside.sum() > 100
        torch.testing.assert_close(mapped[inside], want[inside], atol=1e-4,
                                   rtol=1e-5)
        assert (mapped - flat).abs().max() > 2.0  # really moved

    seen = []
    loss_bbox = fovea.loss_bbox.forward

    def capture(pred, target, weight=None, **kwargs):
        seen.append((pred, target, weight))
        return loss_bbox(pred, target, weight, **kwargs)

    fovea.loss_bbox.forward = capture
    bind(fovea, grids)
    losses, grads, outs = rpn_losses_grads(fovea, feats, gts, metas)
    fovea.loss_bbox.forward = loss_bbox
    assert all(torch.isfinite(v).all() for vs in losses.values()
               for v in vs)
    assert float(sum(losses['loss_rpn_bbox'])) > 0
    assert sum(float(level.grad.abs().sum()) for level in outs[1]) > 0

    # the assignment: on the mapped anchors, against the uniform GT
    results = fovea._raw_positive_infos['sampling_results']
    for i, (res, gt) in enumerate(zip(results, gts)):
        assert res.num_gts == len(gt) and len(res.pos_inds) > 0
        assert torch.equal(res.pos_priors, torch.cat(fovea.mapped_anchors(
            [grids[i]], [anchors])[0])[res.pos_inds])
        iou = bbox_overlaps(res.pos_priors, res.pos_gt_bboxes,
                            is_aligned=True)
        assert bool((iou >= 0.3 - 1e-6).all())  # min_pos_iou
    made_pos = (results[0].pos_inds == k).nonzero().reshape(-1)
    assert len(made_pos) == 1
    assert int(results[0].pos_assigned_gt_inds[made_pos]) == 2
    assert float(bbox_overlaps(results[0].pos_priors[made_pos],
                               made)) > 1 - 1e-5

    # the loss: targets are GT boxes, predictions u of the zoomed boxes
    all_gt = torch.cat([g.bboxes for g in gts])
    deltas = [o.detach().permute(0, 2, 3, 1).reshape(2, -1, 4)
              for o in outs[1]]
    for lvl, (pred, target, weight) in enumerate(seen):
        rows = (weight > 0).any(1)
        num = len(anchors[lvl])
        if not rows.any():
            continue
        dist = (target[rows][:, None] - all_gt[None]).abs().amax(-1)
        assert float(dist.min(1).values.max()) < 1e-5
        for i, grid in enumerate(grids):
            sel = rows[i * num:(i + 1) * num]
            if not sel.any():
                continue
            zoomed = fovea.bbox_coder.decode(anchors[lvl][sel],
                                             deltas[lvl][i][sel])
            got = pred[i * num:(i + 1) * num][sel].detach()
            want = to_uniform_ref(grid, zoomed)
            ok = ((got[:, :2] > 0) & (got[:, 2:] < torch.tensor(
                [W, H]))).all(1)
            torch.testing.assert_close(got[ok], want[ok], atol=1e-4,
                                       rtol=1e-5)

    # a grid with a graph (detection_grad=True): the loss reaches it
    g0, sal = peaked_grid(0.3, 0.4, saliency_grad=True)
    bind(fovea, [g0, grids[1]])
    torch.manual_seed(0)
    losses = fovea.loss_by_feat(*fovea(feats), gts, metas)
    sum(losses['loss_rpn_bbox']).backward()
    assert sal.grad is not None and float(sal.grad.abs().sum()) > 0


def test_rpn_uniform_proposals_are_mapped_by_u():
    """proposal_space='uniform': RPNHead's zoomed proposal B comes out as
    u(B) (clipped), before the NMS (none suppressing here)."""
    plain, fovea = rpn_pair(proposal_space='uniform')
    plain.eval(), fovea.eval()
    feats = features(1)
    _, metas = gt_and_metas()
    grids = peaked_grids()
    bind(fovea, grids)
    cfg = ConfigDict(nms_pre=1000, max_per_img=1000, min_bbox_size=-1,
                     nms=dict(type='nms', iou_threshold=1.0))
    with torch.no_grad():
        outs = plain(feats)
        zoomed = plain.predict_by_feat(*outs, batch_img_metas=metas, cfg=cfg)
        got = fovea.predict_by_feat(*outs, batch_img_metas=metas, cfg=cfg)
        nms = fovea.predict_by_feat(*outs, batch_img_metas=metas)
    for grid, z, g, n in zip(grids, zoomed, got, nms):
        assert len(g) == len(z) > 100
        want = to_uniform_ref(grid, z.bboxes)
        order = torch.argsort(z.scores, descending=True, stable=True)
        assert torch.equal(g.scores, z.scores[order])
        torch.testing.assert_close(g.bboxes, want[order], atol=1e-4,
                                   rtol=1e-5)
        assert (want - z.bboxes).abs().max() > 1.0  # really moved
        # after the NMS: a subset of the mapped boxes, inside the canvas
        assert 0 < len(n) <= 50
        d = (n.bboxes[:, None] - g.bboxes[None]).abs().amax(-1)
        assert float(d.min(1).values.max()) < 1e-5


# ----------------------------------------------------------------------
# the RoI head alone
# ----------------------------------------------------------------------
def roi_losses_grads(head, feats, proposals, batch, seed=0):
    head.zero_grad(set_to_none=True)
    feats = [f.clone().requires_grad_(True) for f in feats]
    torch.manual_seed(seed)  # the RandomSampler
    losses = head.loss(feats, proposals_of(proposals), batch)
    (losses['loss_cls'] + losses['loss_bbox']).backward()
    grads = param_grads(head, {f'feat{i}': f.grad
                               for i, f in enumerate(feats[:4])})
    return losses, grads


@pytest.mark.parametrize('source', [(H, W), (2 * H, 3 * W)])
def test_uniform_grid_is_standard_roi_head(source):
    """A uniform grid: StandardRoIHead's losses, gradients and predictions
    (same reg_decoded_bbox / GIoU loss); exactly where source == canvas."""
    plain, fovea = roi_pair()
    feats = features()
    gts, metas = gt_and_metas()
    batch = samples(gts, metas)
    proposals = random_proposals()
    grids = ZoomGrid.uniform(source, (H, W), batch_size=2)
    bind(fovea, [grids[0], grids[1]])
    exact = source == (H, W)
    want, want_grads = roi_losses_grads(plain, feats, proposals, batch)
    got, got_grads = roi_losses_grads(fovea, feats, proposals, batch)
    assert list(got) == list(want) == ['loss_cls', 'acc', 'loss_bbox']
    assert float(want['loss_bbox']) > 0
    for key in want:
        assert_same(got[key], want[key], exact, msg=key)
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        assert_same(got_grads[name], want_grads[name], exact, rtol=1e-4,
                    atol=1e-5, msg=name)
    plain.eval(), fovea.eval()
    with torch.no_grad():
        want = plain.predict(feats, proposals_of(proposals), batch)
        got = fovea.predict(feats, proposals_of(proposals), batch)
    assert all(len(w) > 0 for w in want)
    for w, g in zip(want, got):
        assert len(g) == len(w)
        assert_same(g.bboxes, w.bboxes, exact, atol=1e-4)
        assert_same(g.scores, w.scores, exact)
        assert torch.equal(g.labels, w.labels)


def test_roi_head_assigns_mapped_proposals_and_pools_zoomed_ones():
    """A peaked zoom: a proposal that is a GT box's zoomed image gets IoU 1
    with it (assigned in the uniform canvas), every sample is pooled at
    its zoomed box (the GT added as proposals at their zoomed image), and
    the GIoU loss compares u of the boxes decoded at the zoomed RoIs with
    the GT boxes; the gradient reaches the grid when it has a graph."""
    _, fovea = roi_pair()
    feats = features()
    gts, metas = gt_and_metas()
    batch = samples(gts, metas)
    grids = peaked_grids()
    # proposals: each GT box's zoomed image, and small random boxes
    g = torch.Generator().manual_seed(0)
    proposals = []
    for grid, gt in zip(grids, GT_BOXES):
        xy = torch.rand(20, 2, generator=g) * torch.tensor([W - 6., H - 6.])
        rand = torch.cat([xy, xy + 2 + 2 * torch.rand(20, 2, generator=g)],
                         1)
        proposals.append(torch.cat([to_zoomed_boxes(grid, gt), rand]))
    for grid, gt, p in zip(grids, GT_BOXES, proposals):
        # the zoomed image really moved, and u brings it back
        assert (p[:len(gt)] - gt).abs().max() > 2.0
        torch.testing.assert_close(to_uniform_boxes(grid, p[:len(gt)]), gt,
                                   atol=1e-3, rtol=1e-5)

    torch.manual_seed(0)
    for i, (grid, gt) in enumerate(zip(grids, gts)):
        res = fovea.assign_and_sample(grid, proposals[i], gt)
        n = len(gt)
        # sampled: the n GT added as proposals, the n zoomed images, no
        # random box
        assert sorted(res.pos_inds.tolist()) == list(range(2 * n))
        order = torch.argsort(res.pos_inds)
        pos_zoomed, pos_uniform = res.pos_priors[order], \
            res.pos_uniform_priors[order]
        assert torch.equal(res.pos_assigned_gt_inds[order],
                           torch.arange(n).repeat(2))
        iou = bbox_overlaps(pos_uniform, gt.bboxes.repeat(2, 1),
                            is_aligned=True)
        assert float(iou.min()) > 0.999
        # pooled at the zoomed boxes: the proposals themselves, and the
        # GT's zoomed images
        assert torch.equal(pos_zoomed[n:], proposals[i][:n])
        torch.testing.assert_close(pos_zoomed[:n], proposals[i][:n])
        assert torch.equal(pos_uniform[:n], gt.bboxes)
        neg = res.neg_inds - n
        assert bool((neg >= n).all())
        assert torch.equal(res.neg_priors, proposals[i][neg])

    # the loss: the RoIs pooled, and the decoded boxes mapped by u
    seen = {}
    forward, loss_bbox = fovea._bbox_forward, fovea.bbox_head.loss_bbox.forward

    def capture_forward(x, rois):
        out = forward(x, rois)
        seen.update(rois=rois, bbox_pred=out['bbox_pred'])
        return out

    def capture_loss(pred, target, *args, **kwargs):
        seen.update(pred=pred, target=target)
        return loss_bbox(pred, target, *args, **kwargs)

    fovea._bbox_forward = capture_forward
    fovea.bbox_head.loss_bbox.forward = capture_loss
    bind(fovea, grids)
    losses, _ = roi_losses_grads(fovea, feats, proposals, batch)
    assert all(torch.isfinite(v) for v in losses.values())
    assert float(losses['loss_bbox']) > 0
    rois = seen['rois']
    # image 0's RoIs: its zoomed samples, positives first
    n0 = len(gts[0])
    first = rois[rois[:, 0] == 0][:2 * n0, 1:]
    for box in proposals[0][:n0]:
        assert float((first - box).abs().amax(1).min()) < 1e-4
    # the targets: GT boxes; the predictions: u of the decoded zoomed boxes
    all_gt = torch.cat([g.bboxes for g in gts])
    dist = (seen['target'][:, None] - all_gt[None]).abs().amax(-1)
    assert float(dist.min(1).values.max()) < 1e-5
    pos = torch.cat([torch.arange(2 * len(gt)) + int(
        (rois[:, 0] < i).sum()) for i, gt in enumerate(gts)])
    labels = torch.cat([torch.arange(len(gt)).repeat(2) % NUM_CLASSES
                        for gt in gts])
    deltas = seen['bbox_pred'].detach().view(len(rois), NUM_CLASSES, 4)
    zoomed = fovea.bbox_head.bbox_coder.decode(rois[pos, 1:],
                                               deltas[pos, labels])
    for i, grid in enumerate(grids):
        sel = rois[pos, 0] == i
        want = to_uniform_ref(grid, zoomed[sel])
        got = seen['pred'][sel].detach()
        ok = ((got[:, :2] > 0) & (got[:, 2:] < torch.tensor([W, H]))).all(1)
        assert ok.sum() > 0
        torch.testing.assert_close(got[ok], want[ok], atol=1e-4, rtol=1e-5)
    fovea._bbox_forward = forward
    fovea.bbox_head.loss_bbox.forward = loss_bbox

    # a grid with a graph (detection_grad=True): the loss reaches it
    g0, sal = peaked_grid(0.3, 0.4, saliency_grad=True)
    bind(fovea, [g0, grids[1]])
    torch.manual_seed(0)
    losses = fovea.loss(feats, proposals_of(proposals), batch)
    losses['loss_bbox'].backward()
    assert sal.grad is not None and float(sal.grad.abs().sum()) > 0


def test_roi_predictions_come_out_mapped_by_u():
    """A prediction whose zoomed-canvas box is B (StandardRoIHead's raw
    output, same weights) comes out as u(B), clipped to the uniform
    canvas, before the NMS."""
    plain, fovea = roi_pair()
    plain.eval(), fovea.eval()
    feats = features(1)
    gts, metas = gt_and_metas()
    proposals = random_proposals(1)
    grids = peaked_grids()
    bind(fovea, grids)
    with torch.no_grad():
        raw = plain.predict_bbox(feats, metas, proposals_of(proposals),
                                 rcnn_test_cfg=None)
        got = fovea.predict_bbox(feats, metas, proposals_of(proposals),
                                 rcnn_test_cfg=None)
        nms = fovea.predict(feats, proposals_of(proposals),
                            samples(gts, metas))
    for grid, r, g, n in zip(grids, raw, got, nms):
        assert r.bboxes.shape == g.bboxes.shape == (len(r), 4 * NUM_CLASSES)
        want = to_uniform_ref(grid, r.bboxes.reshape(-1, 4)).reshape(
            len(r), -1)
        torch.testing.assert_close(g.bboxes, want, atol=1e-4, rtol=1e-5)
        assert torch.equal(g.scores, r.scores)
        assert (want - r.bboxes).abs().max() > 1.0  # really moved
        # after the NMS: mapped boxes of their class, inside the canvas
        assert 0 < len(n) <= 100
        assert bool((n.bboxes[:, 2:] >= n.bboxes[:, :2]).all())
        cand = g.bboxes.view(-1, NUM_CLASSES, 4)[:, n.labels].permute(1, 0, 2)
        d = (n.bboxes[:, None] - cand).abs().amax(-1)
        assert float(d.min(1).values.max()) < 1e-5


def test_no_bound_grids_is_an_error_naming_the_fix():
    _, rpn = rpn_pair()
    _, roi = roi_pair()
    feats = features()
    gts, metas = gt_and_metas(rpn=True)
    rcnn_gts, _ = gt_and_metas()
    batch = samples(rcnn_gts, metas)
    outs = rpn(feats)
    proposals = random_proposals()
    assert not rpn.grids_bound and not roi.grids_bound
    fix = "no grids are bound.*box_space='uniform'.*BoxWarpHook"
    with pytest.raises(RuntimeError, match='FoveaRPNHead.*' + fix):
        rpn.loss_by_feat(*outs, gts, metas)
    with pytest.raises(RuntimeError, match='FoveaRoIHead.*' + fix):
        roi.loss(feats, proposals_of(proposals), batch)
    with pytest.raises(RuntimeError, match='FoveaRoIHead.*' + fix):
        roi.predict(feats, proposals_of(proposals), batch)
    # the default zoomed proposals need no grid; uniform ones do
    assert len(rpn.predict_by_feat(*outs, batch_img_metas=metas)) == 2
    _, uniform = rpn_pair(proposal_space='uniform')
    with pytest.raises(RuntimeError, match='FoveaRPNHead.*' + fix):
        uniform.predict_by_feat(*uniform(feats), batch_img_metas=metas)
    # a binding of another batch size
    bind(roi, [ZoomGrid.uniform((H, W), (H, W), batch_size=1)])
    with pytest.raises(RuntimeError, match='1 zoom grids are bound'):
        roi.loss(feats, proposals_of(proposals), batch)
    roi.hold_grids(None)
    # a disabled preprocessor binds None: RPNHead / StandardRoIHead
    plain_rpn, _ = rpn_pair()
    plain_roi, _ = roi_pair()
    for head in (rpn, roi):
        head.bind_grids([(None, None)])
        assert head.grids_bound and not head.grids_held
    want, _, _ = rpn_losses_grads(plain_rpn, feats, gts, metas)
    got, _, _ = rpn_losses_grads(rpn, feats, gts, metas)
    for key in want:
        for g, w in zip(got[key], want[key]):
            assert torch.equal(g, w), key
    want, _ = roi_losses_grads(plain_roi, feats, proposals, batch)
    got, _ = roi_losses_grads(roi, feats, proposals, batch)
    for key in want:
        assert torch.equal(got[key], want[key]), key
    for head in (rpn, roi):
        head.unbind_grids()
        assert not head.grids_bound


def test_config_errors_name_the_fix():
    register_all_modules()
    cfg = rpn_cfg('FoveaRPNHead')
    with pytest.raises(ValueError, match='reg_decoded_bbox=True.*GIoULoss'):
        MODELS.build(dict(cfg, reg_decoded_bbox=False))
    with pytest.raises(ValueError, match='proposal_space'):
        MODELS.build(dict(cfg, proposal_space='source'))
    cfg = roi_cfg('FoveaRoIHead')
    cfg['bbox_head']['reg_decoded_bbox'] = False
    with pytest.raises(ValueError, match='bbox_head.*reg_decoded_bbox=True'):
        MODELS.build(cfg)
    cfg = roi_cfg('FoveaRoIHead')
    cfg['train_cfg']['sampler'] = dict(
        type='OHEMSampler', num=32, pos_fraction=0.25, neg_pos_ub=-1,
        add_gt_as_proposals=True)
    with pytest.raises(ValueError, match='OHEMSampler'):
        MODELS.build(cfg)


# ----------------------------------------------------------------------
# detectors: the box-warp hook binding the grids
# ----------------------------------------------------------------------
def iou_settings(model):
    model.rpn_head.update(**RPN_IOU)
    model.roi_head.bbox_head.update(**RCNN_IOU)


def fovea_cfg(data, work_dir, **preprocessor):
    cfg = zoomdet_cfg('faster_rcnn', data, work_dir, box_space='uniform',
                      **preprocessor)
    iou_settings(cfg.model)
    cfg.model.rpn_head.type = 'FoveaRPNHead'
    cfg.model.roi_head.type = 'FoveaRoIHead'
    return cfg


def test_detector_with_a_uniform_grid_is_faster_rcnn(tiny_coco, tmp_path):
    """ZoomDetDataPreprocessor(box_space='uniform') at zero offsets with
    FoveaRPNHead / FoveaRoIHead: the plain Faster R-CNN's predictions,
    losses and gradients (same GIoU settings); the hook binds both heads
    for each forward and unbinds them after."""
    plain_cfg = tiny_detector_cfg('faster_rcnn', tiny_coco, str(tmp_path))
    iou_settings(plain_cfg.model)
    plain = build_detector(plain_cfg)
    fovea = build_detector(fovea_cfg(tiny_coco, str(tmp_path)))
    missing, unexpected = fovea.load_state_dict(plain.state_dict(),
                                                strict=False)
    assert not unexpected and all(k.startswith('data_preprocessor.')
                                  for k in missing)
    zoomdet_mm.attach(fovea)  # no _NO_LZU error: the heads are bound
    bound = grid_bound_modules(fovea)
    assert fovea.rpn_head in bound and fovea.roi_head in bound
    calls = []
    for head in (fovea.rpn_head, fovea.roi_head):
        lookup = head.bound_grids

        def record(num, *args, _head=head, _lookup=lookup, **kwargs):
            grids = _lookup(num, *args, **kwargs)
            calls.append((type(_head).__name__, len(grids)))
            return grids

        head.bound_grids = record
    plain.eval(), fovea.eval()
    batch = first_batch(plain_cfg, 'test', batch_size=2)
    with torch.no_grad():
        want = plain.test_step(copy.deepcopy(batch))
        got = fovea.test_step(copy.deepcopy(batch))
    assert ('FoveaRoIHead', 2) in calls
    assert not fovea.rpn_head.grids_bound and not fovea.roi_head.grids_bound
    assert sum(len(w.pred_instances) for w in want) > 0
    for w, g in zip(want, got):
        torch.testing.assert_close(g.pred_instances.bboxes,
                                   w.pred_instances.bboxes, atol=1e-3,
                                   rtol=1e-4)
        torch.testing.assert_close(g.pred_instances.scores,
                                   w.pred_instances.scores, atol=1e-4,
                                   rtol=1e-4)
    plain.train(), fovea.train()
    calls.clear()
    batch = first_batch(plain_cfg, 'train')
    for model in (plain, fovea):
        model.zero_grad(set_to_none=True)
        data = model.data_preprocessor(copy.deepcopy(batch), True)
        torch.manual_seed(0)  # the RandomSamplers
        losses = model(**data, mode='loss')
        model.parse_losses(losses)[0].backward()
        model.got = {k: v for k, v in losses.items()
                     if k.startswith('loss_') and k != 'loss_zoom'}
        model.grads = {n: p.grad for n, p in model.named_parameters()
                       if p.grad is not None
                       and not n.startswith('data_preprocessor')}
    assert {name for name, _ in calls} == {'FoveaRPNHead', 'FoveaRoIHead'}
    assert fovea.got.keys() == plain.got.keys()
    assert float(sum(plain.got['loss_rpn_bbox'])) > 0
    assert float(plain.got['loss_bbox']) > 0
    for key in plain.got:
        got_v, want_v = fovea.got[key], plain.got[key]
        if isinstance(want_v, list):
            got_v, want_v = torch.stack(got_v), torch.stack(want_v)
        torch.testing.assert_close(got_v.detach(), want_v.detach(),
                                   rtol=1e-5, atol=1e-6, msg=key)
    assert fovea.grads.keys() == plain.grads.keys()
    for name in plain.grads:
        torch.testing.assert_close(fovea.grads[name], plain.grads[name],
                                   rtol=1e-4, atol=1e-5, msg=name)


class _Record(Hook):
    """After the runner's init_weights (which zeroes the saliency net's
    last conv): a non-uniform zoom; records the step losses and the
    generator's gradients."""

    def before_train(self, runner) -> None:
        net = runner.model.data_preprocessor.zoom_generator.saliency_net
        torch.manual_seed(1)
        nn.init.normal_(net.offset_conv.weight, std=0.5)
        self.net = net
        self.losses, self.grads = [], []
        optim = runner.optim_wrapper
        step = optim.step

        def step_and_record(**kwargs):
            self.grads.append(sum(float(p.grad.abs().sum())
                                  for p in net.parameters()
                                  if p.grad is not None))
            return step(**kwargs)

        optim.step = step_and_record

    def after_train_iter(self, runner, batch_idx, data_batch=None,
                         outputs=None) -> None:
        self.losses.append({k: float(v.detach())
                            for k, v in outputs.items()})


def test_runner_trains_and_tests_faster_rcnn_in_the_uniform_canvas(
        tiny_coco, tmp_path):
    """Two Runner iterations (box_space='uniform', a learned saliency zoom,
    detection_grad=True, no zoom loss) with finite losses that train the
    generator, then the test loop: COCO metrics of boxes in the original
    image."""
    cfg = fovea_cfg(tiny_coco, str(tmp_path / 'work'), detection_grad=True,
                    zoom_loss=dict(type='ZoomLoss', loss_weight=0.0),
                    zoom_generator=dict(
                        type='SaliencyGenerator',
                        saliency_net=dict(type='OffsetNet', out_channels=1,
                                          base_channels=8)))
    runner = Runner.from_cfg(cfg)
    record = _Record()
    runner.register_hook(record)
    runner.train()
    assert len(record.losses) == 2
    for losses in record.losses:
        assert all(math.isfinite(v) for v in losses.values())
        assert losses['loss_rpn_bbox'] > 0 and losses['loss_bbox'] > 0
    assert len(record.grads) == 2 and all(g > 0 for g in record.grads)
    metrics = runner.test()
    assert 'coco/bbox_mAP' in metrics
    assert all(math.isfinite(v) for v in metrics.values())
    for head in (runner.model.rpn_head, runner.model.roi_head):
        assert isinstance(head, (FoveaRPNHead, FoveaRoIHead))
        assert not head.grids_bound


def test_attach_refuses_one_fovea_head_of_two(tiny_coco, tmp_path):
    """A FoveaRPNHead beside a plain RoI head (or the reverse) would train
    the plain one against boxes of the wrong space: attach says so."""
    for plain in ('rpn_head', 'roi_head'):
        cfg = fovea_cfg(tiny_coco, str(tmp_path))
        cfg.model[plain].type = {'rpn_head': 'RPNHead',
                                 'roi_head': 'StandardRoIHead'}[plain]
        model = build_detector(cfg)
        with pytest.raises(RuntimeError, match='only with both, '
                           'FoveaRPNHead .* and FoveaRoIHead'):
            zoomdet_mm.attach(model)
