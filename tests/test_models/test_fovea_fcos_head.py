"""FOVEA's original-space training for FCOS: ``FoveaFCOSHead``, bound to
each sample's grid by the box-warp hook as ``LZUBackbone`` is."""
import copy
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
from mmdet.structures.bbox import BaseBoxes
from mmdet.utils import register_all_modules
from tiny_configs import tiny_detector_cfg
from zoomdet_mm.models import FoveaFCOSHead
from zoomdet_mm.models.dense_heads.fovea_fcos_head import (to_uniform_boxes,
                                                           to_uniform_points)
from zoomdet_mm.structures import ZoomGrid, attraction

H, W = 64, 96          # zoomed (= uniform) canvas
STRIDES = (4, 8, 16)
HEAD = dict(  # the synthetic benchmark's FCOS head, narrowed
    num_classes=3, in_channels=8, feat_channels=8, stacked_convs=1,
    strides=list(STRIDES), regress_ranges=((-1, 16), (16, 48), (48, 1e8)),
    norm_cfg=dict(type='GN', num_groups=4, requires_grad=True),
    center_sampling=True, center_sample_radius=1.5, norm_on_bbox=False,
    centerness_on_reg=True,
    loss_cls=dict(type='FocalLoss', use_sigmoid=True, gamma=2.0,
                  alpha=0.25, loss_weight=1.0),
    loss_bbox=dict(type='GIoULoss', loss_weight=1.0),
    loss_centerness=dict(type='CrossEntropyLoss', use_sigmoid=True,
                         loss_weight=1.0),
    test_cfg=ConfigDict(nms_pre=1000, min_bbox_size=-1, score_thr=0.0,
                        nms=dict(type='nms', iou_threshold=0.5),
                        max_per_img=100))
BENCH_HEAD = {k: v for k, v in HEAD.items()
              if k in ('center_sampling', 'center_sample_radius',
                       'norm_on_bbox', 'centerness_on_reg', 'loss_bbox')}


def build_heads(seed: int = 0):
    register_all_modules()
    torch.manual_seed(seed)
    plain = MODELS.build(dict(type='FCOSHead', **HEAD))
    plain.init_weights()
    fovea = MODELS.build(dict(type='FoveaFCOSHead', **HEAD))
    fovea.load_state_dict(plain.state_dict())
    return plain, fovea


def features(seed: int = 0, batch: int = 2):
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.randn(batch, 8, H // s, W // s, generator=g)
                 for s in STRIDES)


def gt_and_metas(batch: int = 2):
    boxes = [torch.tensor([[10., 8., 30., 28.], [50., 20., 90., 60.],
                           [40., 30., 47., 37.]]),
             torch.tensor([[4., 4., 60., 40.], [70., 10., 78., 18.]])]
    gts = [InstanceData(bboxes=b, labels=torch.arange(len(b)) % 3)
           for b in boxes[:batch]]
    metas = [dict(img_shape=(H, W), pad_shape=(H, W),
                  batch_input_shape=(H, W), scale_factor=(1.0, 1.0))
             for _ in range(batch)]
    return gts, metas


def peaked_grid(cx, cy, src=(80, 144), saliency_grad=False):
    """Recasens' attraction of a Gaussian saliency peak (source fraction
    ``(cx, cy)``), canvas (H, W) from a source of ``src`` (s != 1)."""
    ys = torch.linspace(0, 1, 17)[:, None]
    xs = torch.linspace(0, 1, 25)[None]
    sal = 1 + 8 * torch.exp(-((xs - cx)**2 + (ys - cy)**2) / (2 * 0.1**2))
    sal = sal[None].requires_grad_(saliency_grad)
    grid = ZoomGrid.from_lattice(attraction(sal, 13.), src, (H, W))
    return grid, sal


def bind(head, grids):
    head.hold_grids([(None, grids)])


def losses_grads(head, feats, gts, metas):
    head.zero_grad(set_to_none=True)
    feats = [f.clone().requires_grad_(True) for f in feats]
    outs = head(feats)
    for level in outs[1]:
        level.retain_grad()
    losses = head.loss_by_feat(*outs, gts, metas)
    sum(losses.values()).backward()
    grads = {n: p.grad.clone() for n, p in head.named_parameters()}
    grads.update({f'feat{i}': f.grad for i, f in enumerate(feats)})
    return losses, grads, outs


# ----------------------------------------------------------------------
# the head alone
# ----------------------------------------------------------------------
@pytest.mark.parametrize('source', [(H, W), (2 * H, 3 * W)])
def test_uniform_grid_is_fcos(source):
    """A uniform grid: FCOSHead's losses, gradients and predictions;
    exactly where source == canvas (u is the identity), through the
    numerical map (points_to_source * s) where the source is larger."""
    plain, fovea = build_heads()
    feats = features()
    gts, metas = gt_and_metas()
    grids = ZoomGrid.uniform(source, (H, W), batch_size=2)
    bind(fovea, [grids[0], grids[1]])
    exact = source == (H, W)
    want, want_grads, want_outs = losses_grads(plain, feats, gts, metas)
    got, got_grads, got_outs = losses_grads(fovea, feats, gts, metas)
    assert float(want['loss_bbox'].detach()) > 0
    assert got.keys() == want.keys()
    for key in want:
        if exact:
            assert torch.equal(got[key], want[key]), key
        else:
            torch.testing.assert_close(got[key], want[key], rtol=1e-5,
                                       atol=1e-6, msg=key)
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        if exact:
            assert torch.equal(got_grads[name], want_grads[name]), name
        else:
            torch.testing.assert_close(got_grads[name], want_grads[name],
                                       rtol=1e-4, atol=1e-6, msg=name)
    plain.eval(), fovea.eval()
    with torch.no_grad():
        outs = plain(feats)
        want = plain.predict_by_feat(*outs, batch_img_metas=metas)
        got = fovea.predict_by_feat(*outs, batch_img_metas=metas)
    assert all(len(w) > 0 for w in want)
    for w, g in zip(want, got):
        if exact:
            assert torch.equal(g.bboxes, w.bboxes)
            assert torch.equal(g.scores, w.scores)
        else:
            torch.testing.assert_close(g.bboxes, w.bboxes, atol=1e-4,
                                       rtol=1e-5)
            torch.testing.assert_close(g.scores, w.scores)
        assert torch.equal(g.labels, w.labels)


def test_nonuniform_grid_maps_priors_boxes_and_trains():
    """A peaked zoom (source 80 x 144 on a 64 x 96 canvas): the priors are
    assigned at points_to_source * s, the IoU loss compares the mapped
    predicted boxes (u of both corners) with the GT boxes, the gradient
    reaches the distances (and the grid, when it has a graph)."""
    _, fovea = build_heads()
    feats = features()
    gts, metas = gt_and_metas()
    g0, _ = peaked_grid(0.3, 0.4)
    g1, _ = peaked_grid(0.7, 0.6)
    grids = [g0, g1]
    scale = torch.tensor([W / 144, H / 80])
    assert (g0.grid - ZoomGrid.uniform((80, 144), (H, W), batch_size=1).grid
            ).abs().max() > 2.0

    # mapped priors: brute-force bilinear interpolation of the grid
    priors = fovea.prior_generator.grid_priors(
        [f.shape[-2:] for f in feats], device='cpu')
    points = torch.cat(priors)
    for grid, mapped in zip(grids, fovea.mapped_priors(grids, [points])):
        g = grid.points(0)
        for (x, y), m in zip(points.tolist()[::7], mapped[::7]):
            fx, fy = x - 0.5, y - 0.5
            x0, y0 = min(int(math.floor(fx)), W - 2), min(
                int(math.floor(fy)), H - 2)
            s, t = fx - x0, fy - y0
            src = ((1 - s) * (1 - t) * g[y0, x0] + s * (1 - t) * g[y0, x0 + 1]
                   + (1 - s) * t * g[y0 + 1, x0] + s * t * g[y0 + 1, x0 + 1])
            torch.testing.assert_close(m, src * scale)

    # the loss: inputs of loss_bbox captured
    seen = {}
    loss_bbox = fovea.loss_bbox.forward

    def capture(pred, target, **kwargs):
        seen.update(pred=pred, target=target)
        return loss_bbox(pred, target, **kwargs)

    fovea.loss_bbox.forward = capture
    bind(fovea, grids)
    losses, grads, outs = losses_grads(fovea, feats, gts, metas)
    assert all(torch.isfinite(v) for v in losses.values())
    assert float(losses['loss_bbox']) > 0
    assert all(float(level.grad.abs().sum()) > 0 for level in outs[1])
    # targets: each is one of its image's GT boxes; predictions: u of the
    # zoomed boxes, i.e. ZoomGrid.to_source (inside the source) times s
    labels, _, mapped = fovea.get_mapped_targets(
        priors, fovea.mapped_priors(grids, priors), gts)
    pos = (labels < fovea.num_classes).nonzero().reshape(-1)
    assert len(pos) == len(seen['target']) > 0
    all_gt = torch.cat([g.bboxes for g in gts])
    dist = (seen['target'][:, None] - all_gt[None]).abs().amax(-1)
    assert float(dist.min(1).values.max()) < 1e-4
    # the assigned points lie inside their (uniform) GT boxes
    inside = ((mapped[pos] > seen['target'][:, :2])
              & (mapped[pos] < seen['target'][:, 2:])).all(1)
    assert bool(inside.all())
    num = [f.shape[-2] * f.shape[-1] for f in feats]
    img = torch.cat([torch.arange(2).repeat_interleave(n) for n in num])
    pts = torch.cat([p.repeat(2, 1) for p in priors])
    preds = torch.cat([o.detach().permute(0, 2, 3, 1).reshape(-1, 4)
                       for o in outs[1]])
    zoomed = fovea.bbox_coder.decode(pts[pos], preds[pos])
    for i, grid in enumerate(grids):
        sel = img[pos] == i
        want = (grid.to_source([zoomed[sel]])[0] * scale.repeat(2)).float()
        got = seen['pred'][sel].detach()
        ok = ((got[:, :2] > 0) & (got[:, 2:] < torch.tensor(
            [W, H]))).all(1)
        assert ok.sum() > 0
        torch.testing.assert_close(got[ok], want[ok], atol=1e-4, rtol=1e-5)
    fovea.loss_bbox.forward = loss_bbox

    # a grid with a graph (the undetached generator's): the loss reaches
    # the saliency through u
    g0, sal = peaked_grid(0.3, 0.4, saliency_grad=True)
    bind(fovea, [g0, g1])
    losses = fovea.loss_by_feat(*fovea(feats), gts, metas)
    losses['loss_bbox'].backward()
    assert sal.grad is not None and float(sal.grad.abs().sum()) > 0


def test_predictions_come_out_mapped_by_u():
    """A prediction whose zoomed-canvas box is B comes out as u(B), i.e.
    ZoomGrid.to_source(B) * s, before NMS (FCOSHead's B, same weights)."""
    plain, fovea = build_heads()
    plain.eval(), fovea.eval()
    feats = features(1)
    _, metas = gt_and_metas()
    grids = [peaked_grid(0.3, 0.4)[0], peaked_grid(0.6, 0.5)[0]]
    scale = torch.tensor([W / 144, H / 80] * 2)
    bind(fovea, grids)
    with torch.no_grad():
        outs = plain(feats)
        zoomed = plain.predict_by_feat(*outs, batch_img_metas=metas,
                                       with_nms=False)
        got = fovea.predict_by_feat(*outs, batch_img_metas=metas,
                                    with_nms=False)
        nms = fovea.predict_by_feat(*outs, batch_img_metas=metas)
    for grid, z, g, n in zip(grids, zoomed, got, nms):
        assert len(z) > 0
        want = (grid.to_source([z.bboxes])[0] * scale).float()
        torch.testing.assert_close(g.bboxes, want, atol=1e-4, rtol=1e-5)
        assert torch.equal(g.scores, z.scores)
        assert (want - z.bboxes).abs().max() > 1.0  # really moved
        torch.testing.assert_close(
            to_uniform_boxes(grid, z.bboxes),
            to_uniform_points(grid, z.bboxes.reshape(-1, 2)).reshape(-1, 4))
        # after NMS: a subset of the mapped boxes, inside the canvas
        assert 0 < len(n) <= len(g)
        assert bool((n.bboxes[:, 2:] >= n.bboxes[:, :2]).all())
        d = (n.bboxes[:, None] - g.bboxes[None]).abs().amax(-1)
        assert float(d.min(1).values.max()) < 1e-5


def test_no_bound_grids_is_an_error_naming_the_fix():
    _, fovea = build_heads()
    feats = features()
    gts, metas = gt_and_metas()
    outs = fovea(feats)
    assert not fovea.grids_bound
    with pytest.raises(RuntimeError, match='no grids are bound.*'
                       "box_space='uniform'.*BoxWarpHook"):
        fovea.loss_by_feat(*outs, gts, metas)
    with pytest.raises(RuntimeError, match='no grids are bound'):
        fovea.predict_by_feat(*outs, batch_img_metas=metas)
    # a binding of another batch size
    bind(fovea, [ZoomGrid.uniform((H, W), (H, W), batch_size=1)])
    with pytest.raises(RuntimeError, match='1 zoom grids are bound'):
        fovea.loss_by_feat(*outs, gts, metas)
    fovea.hold_grids(None)
    # a disabled preprocessor binds None: FCOSHead
    fovea.bind_grids([(None, None)])
    assert fovea.grids_bound and not fovea.grids_held
    losses = fovea.loss_by_feat(*outs, gts, metas)
    assert torch.isfinite(losses['loss_bbox'])
    fovea.unbind_grids()
    assert not fovea.grids_bound


# ----------------------------------------------------------------------
# detectors: the box-warp hook binding the grids
# ----------------------------------------------------------------------
def fovea_cfg(data, work_dir, **preprocessor):
    cfg = zoomdet_cfg('fcos', data, work_dir, box_space='uniform',
                      **preprocessor)
    cfg.model.bbox_head.update(type='FoveaFCOSHead', **BENCH_HEAD)
    return cfg


def test_detector_with_a_uniform_grid_is_fcos(tiny_coco, tmp_path):
    plain_cfg = tiny_detector_cfg('fcos', tiny_coco, str(tmp_path))
    plain_cfg.model.bbox_head.update(**BENCH_HEAD)
    plain = build_detector(plain_cfg)
    fovea = build_detector(fovea_cfg(tiny_coco, str(tmp_path)))
    missing, unexpected = fovea.load_state_dict(plain.state_dict(),
                                                strict=False)
    assert not unexpected and all(k.startswith('data_preprocessor.')
                                  for k in missing)
    zoomdet_mm.attach(fovea)
    plain.eval(), fovea.eval()
    batch = first_batch(plain_cfg, 'test', batch_size=2)
    with torch.no_grad():
        want = plain.test_step(copy.deepcopy(batch))
        got = fovea.test_step(copy.deepcopy(batch))
    assert not fovea.bbox_head.grids_bound
    assert sum(len(w.pred_instances) for w in want) > 0
    for w, g in zip(want, got):
        torch.testing.assert_close(g.pred_instances.bboxes,
                                   w.pred_instances.bboxes, atol=1e-3,
                                   rtol=1e-4)
        torch.testing.assert_close(g.pred_instances.scores,
                                   w.pred_instances.scores, atol=1e-4,
                                   rtol=1e-4)
    plain.train(), fovea.train()
    batch = first_batch(plain_cfg, 'train')
    for model in (plain, fovea):
        model.zero_grad(set_to_none=True)
        data = model.data_preprocessor(copy.deepcopy(batch), True)
        losses = model(**data, mode='loss')
        model.parse_losses(losses)[0].backward()
        model.got = {k: v.detach() for k, v in losses.items()
                     if k.startswith('loss_') and k != 'loss_zoom'}
        model.grads = {n: p.grad for n, p in model.named_parameters()
                       if p.grad is not None
                       and not n.startswith('data_preprocessor')}
    assert fovea.got.keys() == plain.got.keys()
    for key in plain.got:
        torch.testing.assert_close(fovea.got[key], plain.got[key],
                                   rtol=1e-5, atol=1e-6, msg=key)
    assert fovea.grads.keys() == plain.grads.keys()
    for name in plain.grads:
        torch.testing.assert_close(fovea.grads[name], plain.grads[name],
                                   rtol=1e-4, atol=1e-5, msg=name)


class _Record(Hook):
    """After the runner's init_weights (which zeroes the saliency net's
    last conv): a non-uniform zoom; records the start weights, the step
    losses and the generator's gradients."""

    def before_train(self, runner) -> None:
        net = runner.model.data_preprocessor.zoom_generator.saliency_net
        torch.manual_seed(1)
        nn.init.normal_(net.offset_conv.weight, std=0.5)
        self.net = net
        self.start = [p.detach().clone() for p in net.parameters()]
        self.losses, self.grads = [], []
        # the generator's gradient of each step, before the optimizer
        # zeroes it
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


def test_runner_trains_the_generator_through_the_head(
        tiny_coco, tmp_path):
    """Two Runner iterations, box_space='uniform', a learned saliency
    zoom, detection_grad=True and no zoom loss: finite losses, and the
    detection loss alone trains the generator (through the zoomed image;
    the grid bound to the head is the preprocessor's detached one)."""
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
        assert losses['loss_bbox'] > 0
    assert len(record.grads) == 2 and all(g > 0 for g in record.grads)
    assert any(not torch.equal(p, q) for p, q in
               zip(record.net.parameters(), record.start))
    assert not runner.model.bbox_head.grids_bound
