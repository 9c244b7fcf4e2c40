"""DDP (2 gloo processes on CPU, each with its own batch, a real learning
rate): the OffsetNet runs in the data preprocessor, before DDP's forward,
and must still train in step on every rank.

Every rank runs one step the way mmengine's Runner does (its
``MMDistributedDataParallel`` with the Runner's ``broadcast_buffers=False``
and ``find_unused_parameters=False``, then ``train_step(data,
optim_wrapper)``). DDP averages the gradients over the ranks, so after the
step every parameter (the OffsetNet's included) must be the same on both
ranks, and be the single-process SGD step with the mean of the two ranks'
single-process gradients.

That is *not* in general the single-process step on the union batch of
both ranks' images: BN layers (the ResNet's, the OffsetNet's) normalise by
per-rank batch statistics, RetinaNet divides its losses by the number of
positive anchors of the rank's own batch (mmdet does not all-reduce it
there; FCOS does), and the zoom loss is a mean over the rank's own boxes.
On the tiny batch both halves happen to have 39 positive anchors and 7 GT
boxes, so the gap printed by ``test_union_batch_gap_is_bns_alone`` (relative
L2: OffsetNet 8.7e-2, detector 2.8e-2) is BN's alone: with every BN in eval
mode it falls to 4e-8 and 1e-6.
"""
import copy
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp
from mmdet.utils import register_all_modules
from zoom_helpers import build_detector, first_batch, zoomdet_cfg

import zoomdet_mm

LR = 0.1
KIND = 'retinanet'
OFFSET_PREFIX = 'data_preprocessor.zoom_generator.offset_net.'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _split(batch: dict) -> list:
    """The 4-image batch as two 2-image batches (one per rank)."""
    return [{k: v[i:i + 2] for k, v in batch.items()} for i in (0, 2)]


def _make_offsets_nonzero(model: torch.nn.Module) -> None:
    """A fresh OffsetNet's last conv is zero, so only that conv would get a
    gradient; a small fixed weight makes every OffsetNet layer train."""
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        conv.weight.copy_(torch.randn(conv.weight.shape, generator=gen)
                          * 1e-3)


def _build(cfg_dict: dict) -> torch.nn.Module:
    from mmengine.config import Config
    model = build_detector(Config(cfg_dict))
    if model.data_preprocessor.enabled:
        _make_offsets_nonzero(model)
    return model


class _GradRecorder:
    """Keeps a copy of every gradient when the optimizer is about to step
    (``OptimWrapper.update_params`` zeroes them right after)."""

    def __init__(self, model: torch.nn.Module, optimizer) -> None:
        self.grads = {}
        names = {p: n for n, p in model.named_parameters()}

        def hook(opt, args, kwargs):
            for group in opt.param_groups:
                for p in group['params']:
                    if p.grad is not None:
                        self.grads[names[p]] = p.grad.detach().clone()

        optimizer.register_step_pre_hook(hook)


def _params(model: torch.nn.Module) -> dict:
    return {n: p.detach().clone() for n, p in model.named_parameters()}


def _two_steps(cfg_dict: dict, batch: dict) -> dict:
    """Two DDP train steps (find_unused_parameters=False): the error, or
    the parameters after them."""
    from mmengine.model import MMDistributedDataParallel
    from mmengine.optim import OptimWrapper
    try:
        model = _build(cfg_dict)
        ddp = MMDistributedDataParallel(module=model, broadcast_buffers=False,
                                        find_unused_parameters=False)
        zoomdet_mm.attach(ddp)
        optim = OptimWrapper(torch.optim.SGD(ddp.parameters(), lr=LR))
        for _ in range(2):
            ddp.train_step(copy.deepcopy(batch), optim)
        return dict(error=None, params=_params(model))
    except Exception as e:  # noqa: BLE001 (reported by the test)
        return dict(error=f'{type(e).__name__}: {e}')


def _rank_worker(rank: int, world: int, port: int, zoom_cfg: dict,
                 plain_cfg: dict, no_boxes_cfg: dict, batches: list,
                 out_dir: str) -> None:
    import torch.distributed as dist
    from mmengine.model import MMDistributedDataParallel
    from mmengine.optim import OptimWrapper
    torch.set_num_threads(1)
    os.environ.update(MASTER_ADDR='localhost', MASTER_PORT=str(port))
    dist.init_process_group('gloo', rank=rank, world_size=world)
    result = {}
    try:
        # 1. ZoomDet: one step on this rank's own batch
        model = _build(zoom_cfg)
        ddp = MMDistributedDataParallel(module=model, broadcast_buffers=False,
                                        find_unused_parameters=False)
        zoomdet_mm.attach(ddp)
        optimizer = torch.optim.SGD(ddp.parameters(), lr=LR)
        recorder = _GradRecorder(model, optimizer)
        log_vars = ddp.train_step(copy.deepcopy(batches[rank]),
                                  OptimWrapper(optimizer))
        result['zoom'] = dict(grads=recorder.grads, params=_params(model),
                              log_vars={k: float(v)
                                        for k, v in log_vars.items()})
        # 2. enabled=False: the plain detector, two steps
        result['disabled'] = _two_steps(plain_cfg, batches[rank])
        # 3. the synthetic config's zoom (separable field, zoom loss alone
        # trains the offsets) with no box in the loss's size range: the
        # OffsetNet's gradient is zero, but must still reach DDP
        result['no_boxes'] = _two_steps(no_boxes_cfg, batches[rank])
    finally:
        torch.save(result, os.path.join(out_dir, f'rank{rank}.pt'))
        dist.destroy_process_group()


def _local_grads(model: torch.nn.Module, batch: dict) -> dict:
    """Single-process gradients of ``train_step``'s loss on ``batch``."""
    model.zero_grad(set_to_none=True)
    data = model.data_preprocessor(copy.deepcopy(batch), True)
    loss, _ = model.parse_losses(model(**data, mode='loss'))
    loss.backward()
    grads = {n: p.grad.detach().clone() for n, p in model.named_parameters()
             if p.grad is not None}
    model.zero_grad(set_to_none=True)
    return grads


@pytest.fixture(scope='module')
def ddp_run(tiny_coco, tmp_path_factory):
    """Both ranks' results, and the single-process references."""
    register_all_modules()
    tmp = tmp_path_factory.mktemp('ddp')
    zoom_cfg = zoomdet_cfg(KIND, tiny_coco, str(tmp))
    plain_cfg = zoomdet_cfg(KIND, tiny_coco, str(tmp), enabled=False)
    no_boxes_cfg = zoomdet_cfg(
        KIND, tiny_coco, str(tmp), field='separable', detection_grad=False,
        zoom_loss=dict(type='ZoomLoss', size_range=(0, 2)))
    union = first_batch(zoom_cfg, 'train', batch_size=4)
    batches = _split(union)
    ctx, port = mp.get_context('spawn'), _free_port()
    procs = [ctx.Process(target=_rank_worker,
                         args=(r, 2, port, zoom_cfg.to_dict(),
                               plain_cfg.to_dict(), no_boxes_cfg.to_dict(),
                               batches, str(tmp)))
             for r in range(2)]
    for p in procs:
        p.start()
    # the references, while the ranks run
    model = _build(zoom_cfg.to_dict())
    zoomdet_mm.attach(model)
    model.train()
    start = _params(model)
    local = [_local_grads(model, b) for b in batches]
    whole = _local_grads(model, union)
    # the same with every BN on its running statistics: the gap's cause
    for m in model.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.eval()
    local_bn_eval = [_local_grads(model, b) for b in batches]
    whole_bn_eval = _local_grads(model, union)
    for p in procs:
        p.join(timeout=300)
    assert all(p.exitcode == 0 for p in procs), [p.exitcode for p in procs]
    ranks = [torch.load(str(tmp / f'rank{r}.pt')) for r in range(2)]
    return dict(ranks=ranks, start=start, local=local, union=whole,
                local_bn_eval=local_bn_eval, union_bn_eval=whole_bn_eval)


def _offset_names(grads: dict) -> list:
    return sorted(n for n in grads if n.startswith(OFFSET_PREFIX))


def test_offset_net_gradients_are_all_reduced(ddp_run):
    """After one step the OffsetNet's gradients are the same on both ranks
    and are the mean of the two ranks' own gradients. A failure means the
    zoom modules, run before DDP's forward, are left out of DDP's
    all-reduce: each rank's OffsetNet would drift off on its own data."""
    zoom = [r['zoom'] for r in ddp_run['ranks']]
    local = ddp_run['local']
    names = _offset_names(local[0])
    assert len(names) >= 10 and names == _offset_names(zoom[0]['grads'])
    # the two ranks' own gradients differ: the test could see a missing
    # all-reduce
    assert not torch.allclose(local[0][names[-2]], local[1][names[-2]],
                              rtol=1e-3)
    for name in sorted(local[0]):
        mean = (local[0][name] + local[1][name]) / 2
        for r in range(2):
            torch.testing.assert_close(zoom[r]['grads'][name], mean,
                                       rtol=1e-4, atol=1e-7,
                                       msg=f'rank {r}: {name}')
        assert torch.equal(zoom[0]['grads'][name], zoom[1]['grads'][name])


def test_parameters_after_the_step_agree_across_ranks(ddp_run):
    """SGD with the averaged gradient: every parameter, the OffsetNet's
    included, identical on both ranks and equal to the single-process
    update ``p - lr * mean(grad)``."""
    zoom = [r['zoom'] for r in ddp_run['ranks']]
    start, local = ddp_run['start'], ddp_run['local']
    moved = 0
    for name, p0 in start.items():
        assert torch.equal(zoom[0]['params'][name], zoom[1]['params'][name])
        if name not in local[0]:
            continue
        want = p0 - LR * (local[0][name] + local[1][name]) / 2
        torch.testing.assert_close(zoom[0]['params'][name], want, rtol=1e-5,
                                   atol=1e-7, msg=name)
        moved += name.startswith(OFFSET_PREFIX) and not torch.equal(
            want, p0)
    assert moved >= 10
    assert all('loss_zoom' in z['log_vars'] for z in zoom)


def union_gap(ddp_run, bn: str = 'train') -> dict:
    """Relative L2 gap between the DDP gradient (the mean of the ranks'
    own, as ``test_offset_net_gradients_are_all_reduced`` shows) and the
    single-process gradient on the union batch, for the OffsetNet and the
    detector; ``bn='eval'``: every BN on its running statistics."""
    suffix = '' if bn == 'train' else '_bn_eval'
    local, union = ddp_run['local' + suffix], ddp_run['union' + suffix]
    out = {}
    for part, keep in (('offset_net', lambda n: n.startswith(OFFSET_PREFIX)),
                       ('detector', lambda n: not n.startswith(
                           'data_preprocessor.'))):
        names = [n for n in union if keep(n)]
        ddp = torch.cat([((local[0][n] + local[1][n]) / 2).flatten()
                         for n in names])
        one = torch.cat([union[n].flatten() for n in names])
        out[part] = float((ddp - one).norm() / one.norm())
    return out


def test_union_batch_gap_is_bns_alone(ddp_run, capsys):
    """Not an equality (see the module docstring): the gap is printed for
    docs/usage.md. It is of the size the docstring states with BN's batch
    statistics, and falls to float rounding without them: anything else
    that differs between ranks (a loss normaliser, the zoom loss's mean,
    a grid built from the other rank's images) would show there."""
    gap, bn_eval = union_gap(ddp_run), union_gap(ddp_run, bn='eval')
    with capsys.disabled():
        print(f'\nDDP vs union-batch gradient, relative L2 gap: {gap}; '
              f'BN in eval mode: {bn_eval}')
    assert 1e-3 < gap['offset_net'] < 0.2 and 1e-3 < gap['detector'] < 0.1
    assert bn_eval['offset_net'] < 1e-6 and bn_eval['detector'] < 1e-5


def test_disabled_preprocessor_trains_under_ddp(ddp_run):
    """enabled=False is the plain detector: two DDP steps with
    find_unused_parameters=False (mmengine's default) must run. A failure
    (DDP's 'Expected to have finished reduction in the prior iteration')
    means the preprocessor built an OffsetNet that never gets a gradient."""
    for r, rank in enumerate(ddp_run['ranks']):
        assert rank['disabled']['error'] is None, (r, rank['disabled'])
    a, b = (rank['disabled']['params'] for rank in ddp_run['ranks'])
    for name in a:
        assert torch.equal(a[name], b[name]), name


def test_zoom_loss_without_boxes_still_syncs_under_ddp(ddp_run):
    """detection_grad=False and no GT box in the zoom loss's size range (a
    batch without small objects): the loss is 0, but the OffsetNet must
    stay in the graph, or DDP (find_unused_parameters=False) stops at the
    second step; its parameters stay equal on both ranks."""
    for r, rank in enumerate(ddp_run['ranks']):
        assert rank['no_boxes']['error'] is None, (r, rank['no_boxes'])
    a, b = (rank['no_boxes']['params'] for rank in ddp_run['ranks'])
    assert _offset_names(a)
    for name in a:
        assert torch.equal(a[name], b[name]), name


def test_disabled_preprocessor_builds_no_offset_net(tiny_coco, tmp_path):
    """With enabled=False the preprocessor is the plain parent, so it must
    own no parameters: an unused OffsetNet is dead weight in the checkpoint
    and the optimizer, and breaks DDP with find_unused_parameters=False."""
    cfg = zoomdet_cfg(KIND, tiny_coco, str(tmp_path), enabled=False)
    model = build_detector(cfg)
    owned = [n for n, _ in model.data_preprocessor.named_parameters()]
    assert owned == [], f'{len(owned)} unused parameters: {owned[:3]}...'
