"""The GPU check: what no CPU run can show, in one script of minutes.

Four parts, one JSON (``gpu_check.json``) and one markdown table
(``gpu_check.md``) in ``--out``:

1. *checks* on the device: the zoom at zero offsets gives the plain
   detector's input and predictions; the box transforms, the warp and
   the magnification give the CPU's results; the gradients of the zoom
   (through ``grid_sample``'s backward) match the CPU's; and
   ``deterministic=True`` is handled (the zoom's clear error where the
   warp's backward has no deterministic kernel, a training step without
   it).
2. *training*: Faster R-CNN R50-FPN ZoomDet (``--configs``' first) for
   ``--iters`` iterations on synthetic drone frames at ``--shape``, fp32
   and with mmengine's ``AmpOptimWrapper``, beside its uniform twin: no
   NaN, the zoom ratio of the small boxes rising, the peak memory.
3. *Table 7* (the paper's cost table): parameters, FLOPs (the zoom
   included, as ``tools/analysis/zoom_cost.py`` counts them) and batch-1
   latency of uniform / ZoomDet / ZoomDet-rb in fp32 and fp16 (autocast),
   warmed up, synchronised and timed in alternation; and the train-step
   time of each.
4. the two files.

Run it the day a GPU is lent (about 3-5 minutes on one)::

    python tools/gpu_check.py --out outputs/gpu_check      # make gpu-check

The CPU dry run (``--device cpu --tiny``: a ResNet-18 Faster R-CNN of 16
base channels, 96 x 128 frames, 2 iterations; no amp rows and no fp16
latency, see :data:`NO_CPU_HALF`) runs in the test suite, so that the
script cannot rot before then; its numbers mean nothing.
"""
import argparse
import contextlib
import copy
import json
import math
import os
import os.path as osp
import platform
import statistics
import sys
import time
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

# cuBLAS reads this when it starts: deterministic matrix products need it
# (the deterministic part of the checks), and it costs nothing otherwise.
os.environ.setdefault('CUBLAS_WORKSPACE_CONFIG', ':4096:8')

import numpy as np  # noqa: E402
import torch  # noqa: E402
from mmengine.config import Config, ConfigDict  # noqa: E402
from mmengine.optim import build_optim_wrapper  # noqa: E402
from mmengine.structures import InstanceData  # noqa: E402

from mmdet.structures import DetDataSample  # noqa: E402

from zoomdet_mm.apis import count_flops, time_round_robin  # noqa: E402
from zoomdet_mm.apis.uniform_twin import (  # noqa: E402
    WRAPPING_BACKBONES, build_models, make_batch, train_step_fn)
from zoomdet_mm.datasets.synthetic_drone import (  # noqa: E402
    SyntheticDroneSpec, render_frame)
from zoomdet_mm.structures import ZoomGrid  # noqa: E402

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
SEADRONESSEE = osp.join(REPO, 'configs', 'uav', 'seadronessee')
#: ZoomDet and ZoomDet-rb of one Faster R-CNN R50-FPN (Table 7's rows
#: share their uniform twin, so they must zoom the same detector).
DEFAULT_CONFIGS = (
    osp.join(SEADRONESSEE,
             'faster-rcnn_r50_fpn_zoomdet_4xb2-24e_seadronessee.py'),
    osp.join(SEADRONESSEE,
             'faster-rcnn_r50_fpn_zoomdet-rb_4xb2-24e_seadronessee.py'))
DEFAULT_NAMES = ('zoomdet', 'zoomdet-rb')
TINY_SHAPE = (96, 128)
TINY_CHANNELS = 16  # ResNet-18 stem / base channels of the dry run


# ----------------------------------------------------------------------
# models
# ----------------------------------------------------------------------
def shrink_faster_rcnn(model: ConfigDict) -> None:
    """A CPU-sized Faster R-CNN of the same structure, in place: ResNet-18
    of :data:`TINY_CHANNELS` base channels, FPN and heads twice as wide,
    an OffsetNet as narrow, fewer proposals."""
    wrapper = model.backbone if model.backbone.type in WRAPPING_BACKBONES \
        else None
    inner = wrapper.backbone if wrapper is not None else model.backbone
    inner.update(depth=18, base_channels=TINY_CHANNELS,
                 stem_channels=TINY_CHANNELS, frozen_stages=-1,
                 norm_eval=False, init_cfg=None)
    # BasicBlock (expansion 1): stage i has base_channels * 2**i channels.
    channels = [TINY_CHANNELS * 2**i for i in inner.out_indices]
    if wrapper is not None and 'in_channels' in wrapper:
        wrapper.in_channels = channels[wrapper.get('offset_level', 1)]
    width = 2 * TINY_CHANNELS
    model.neck.update(in_channels=channels, out_channels=width)
    model.rpn_head.update(in_channels=width, feat_channels=width)
    model.roi_head.bbox_roi_extractor.out_channels = width
    model.roi_head.bbox_head.update(in_channels=width,
                                    fc_out_channels=2 * width)
    for proposals in (model.train_cfg.rpn_proposal, model.test_cfg.rpn):
        proposals.update(nms_pre=200, max_per_img=50)
    model.train_cfg.rpn.sampler.num = 64
    model.train_cfg.rcnn.sampler.num = 32
    offset_net = model.data_preprocessor.get('offset_net')
    if offset_net:
        offset_net.update(base_channels=TINY_CHANNELS)


def without_downloads(cfg: Config) -> Config:
    """A copy of ``cfg`` whose ``init_weights`` fetches nothing (the GPU
    machine may have no network): no pretrained backbone, no pretrained
    OffsetNet; every weight from its module's own initialisation."""
    cfg = copy.deepcopy(cfg)
    backbone = cfg.model.backbone
    if backbone.type in WRAPPING_BACKBONES:
        backbone = backbone.backbone
    backbone.init_cfg = None
    offset_net = cfg.model.data_preprocessor.get('offset_net')
    if offset_net:
        offset_net.pop('init_cfg', None)
        offset_net.pop('pretrained', None)
    return cfg


def load_configs(paths: Sequence[str], tiny: bool) -> List[Config]:
    cfgs = [without_downloads(Config.fromfile(p)) for p in paths]
    if tiny:
        for cfg in cfgs:
            shrink_faster_rcnn(cfg.model)
    return cfgs


def initialised_models(cfgs: Sequence[Config]
                       ) -> Tuple[torch.nn.Module, List[torch.nn.Module]]:
    """``build_models`` with every module's own initialisation (mmdet's
    heads, OffsetNet's zero last convolution), the detector's weights
    shared: what training starts from."""
    uniform, zooms = build_models(cfgs)
    torch.manual_seed(0)
    uniform.init_weights()
    for zoom in zooms:
        zoom.init_weights()
        zoom.load_state_dict(uniform.state_dict(), strict=False)
    return uniform, zooms


# ----------------------------------------------------------------------
# data
# ----------------------------------------------------------------------
def synthetic_frames(shape: Tuple[int, int], count: int,
                     seed: int = 0) -> List[dict]:
    """``count`` synthetic drone frames of ``shape`` (h, w), each a
    one-image batch as a dataloader gives it (uint8 CHW, GT boxes and
    labels; small objects in clusters)."""
    h, w = shape
    spec = SyntheticDroneSpec(num_train=count, width=w, height=h)
    batches = []
    for index in range(count):
        image, boxes, labels = render_frame(spec, seed, 'train', index)
        sample = DetDataSample(metainfo=dict(
            img_shape=(h, w), ori_shape=(h, w), pad_shape=(h, w),
            scale_factor=(1.0, 1.0), img_id=index, flip=False))
        sample.gt_instances = InstanceData(
            bboxes=torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
            labels=torch.tensor(labels, dtype=torch.long))
        chw = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0,
                                                                    1)))
        batches.append(dict(inputs=[chw], data_samples=[sample]))
    return batches


def collate(batches: Sequence[dict]) -> dict:
    return dict(inputs=[x for b in batches for x in b['inputs']],
                data_samples=[s for b in batches for s in b['data_samples']])


# ----------------------------------------------------------------------
# 1. checks
# ----------------------------------------------------------------------
def max_difference(a: Sequence[torch.Tensor],
                   b: Sequence[torch.Tensor]) -> float:
    return max((float((x.cpu().double() - y.cpu().double()).abs().max())
                for x, y in zip(a, b) if x.numel()), default=0.0)


def check_zero_offsets(cfg: Config, shape: Tuple[int, int],
                       device: str) -> dict:
    """ZoomDet at zero offsets (a fresh OffsetNet), canvas = source: the
    plain detector's input and predictions, on the device."""
    cfg = copy.deepcopy(cfg)
    cfg.model.test_cfg.rcnn.score_thr = 0.0  # a random detector scores low
    uniform, (zoom, ) = build_models([cfg])
    uniform.to(device)
    zoom.to(device)
    batch = make_batch(shape)
    with torch.no_grad():
        plain_input = uniform.data_preprocessor(copy.deepcopy(batch),
                                                False)['inputs']
        zoom_input = zoom.data_preprocessor(copy.deepcopy(batch),
                                            False)['inputs']
        want = uniform.test_step(copy.deepcopy(batch))[0].pred_instances
        got = zoom.test_step(copy.deepcopy(batch))[0].pred_instances
    input_diff = float((plain_input - zoom_input).abs().max())
    same_count = len(want) == len(got)
    box_diff = max_difference([want.bboxes], [got.bboxes]) if same_count \
        else math.inf
    score_diff = max_difference([want.scores], [got.scores]) if same_count \
        else math.inf
    passed = (input_diff <= 1e-3 and same_count and len(want) > 0
              and box_diff <= 1e-2 and score_diff <= 1e-4)
    return dict(name='zero offsets = plain detector', passed=passed,
                detail=f'input max |diff| {input_diff:.2e}, '
                f'{len(got)} / {len(want)} boxes, boxes max |diff| '
                f'{box_diff:.2e} px, scores {score_diff:.2e}')


def _smooth_offsets(batch: int, seed: int, scale: float = 0.15
                    ) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return scale * torch.randn(batch, 2, 6, 8, generator=gen)


def _random_boxes(n: int, shape: Tuple[int, int],
                  seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    h, w = shape
    xy = torch.rand(n, 2, generator=gen) * torch.tensor([w * 0.9, h * 0.9])
    wh = 2 + torch.rand(n, 2, generator=gen) * torch.tensor([w, h]) * 0.1
    return torch.cat([xy, xy + wh], 1)


def check_box_transforms(shape: Tuple[int, int], device: str) -> dict:
    """One non-uniform grid (a 2x source, smooth random offsets) on the
    CPU and on the device: the same boxes both ways, warp and
    magnification."""
    h, w = shape
    src_shape = (2 * h, 2 * w)
    offsets = _smooth_offsets(2, seed=1)
    boxes = [_random_boxes(200, src_shape, seed=2 + i) for i in range(2)]
    canvas_boxes = [_random_boxes(200, shape, seed=4 + i) for i in range(2)]
    image = torch.rand(2, 3, *src_shape,
                       generator=torch.Generator().manual_seed(6)) * 255

    def run(dev: str) -> Dict[str, List[torch.Tensor]]:
        grid = ZoomGrid.from_offsets(offsets.to(dev), src_shape, shape)
        moved = [b.to(dev) for b in boxes]
        return dict(
            nearest=grid.to_zoomed(moved, mode='nearest'),
            exact=grid.to_zoomed(moved, mode='exact'),
            to_source=grid.to_source([b.to(dev) for b in canvas_boxes]),
            warp=[grid.warp(image.to(dev))],
            magnification=grid.magnification(moved))

    cpu, dev = run('cpu'), run(device)
    diffs = {k: max_difference(cpu[k], dev[k]) for k in cpu}
    # a corner exactly between two lattice corners may round either way:
    # count the nearest-corner boxes that moved, allow one in a hundred
    moved = sum(int(((a.cpu() - b.cpu()).abs() > 1e-3).any(1).sum())
                for a, b in zip(cpu['nearest'], dev['nearest']))
    passed = (diffs['exact'] <= 1e-2 and diffs['to_source'] <= 1e-2
              and diffs['warp'] <= 0.5 and diffs['magnification'] <= 1e-3
              and moved <= 4)
    detail = ', '.join(f'{k} {v:.2e}' for k, v in diffs.items())
    return dict(name='box transforms, warp, magnification = CPU',
                passed=passed,
                detail=f'max |diff|: {detail}; nearest-corner boxes moved: '
                f'{moved} / 400')


def _zoom_gradients(zoom: torch.nn.Module,
                    batch: dict) -> Dict[str, torch.Tensor]:
    """Gradients of the zoom generator's parameters under a fixed random
    linear loss of the canvas (through the warp's backward) plus the zoom
    loss."""
    pre = zoom.data_preprocessor
    zoom.train()
    zoom.zero_grad(set_to_none=True)
    data = pre(copy.deepcopy(batch), True)
    canvas = data['inputs']
    weights = torch.randn(canvas.shape,
                          generator=torch.Generator().manual_seed(7))
    loss = (canvas * weights.to(canvas.device)).mean()
    loss = loss + pre.loss_zoom(data['data_samples'])['loss_zoom']
    loss.backward()
    zoom.eval()
    return {n: p.grad.detach().cpu() for n, p in
            pre.zoom_generator.named_parameters() if p.grad is not None}


def check_gradients(cfg: Config, shape: Tuple[int, int],
                    device: str) -> dict:
    """The zoom's gradients (detection_grad=True: through grid_sample's
    backward, and the zoom loss), CPU against the device, from one
    non-zero OffsetNet."""
    cfg = copy.deepcopy(cfg)
    cfg.model.data_preprocessor.detection_grad = True
    batch = make_batch(shape, seed=3)
    grads = []
    for dev in ('cpu', device):
        _, (zoom, ) = build_models([cfg])  # seed 0: the same weights
        conv = zoom.data_preprocessor.zoom_generator.offset_net.offset_conv
        with torch.no_grad():  # offsets of a few pixels
            conv.weight.normal_(0.0, 0.03,
                                generator=torch.Generator().manual_seed(0))
        grads.append(_zoom_gradients(zoom.to(dev), batch))
    cpu, dev = grads
    worst, name = 0.0, ''
    for key, g in cpu.items():
        error = float((dev[key] - g).norm() / g.norm().clamp_min(1e-12))
        if error >= worst:
            worst, name = error, key
    passed = bool(cpu) and cpu.keys() == dev.keys() and worst <= 1e-3
    return dict(name='zoom gradients = CPU', passed=passed,
                detail=f'{len(cpu)} tensors, worst relative error '
                f'{worst:.2e} ({name})')


@contextlib.contextmanager
def deterministic_algorithms(warn_only: bool = False) -> Iterator[None]:
    """``torch.use_deterministic_algorithms(True)`` (mmengine's
    ``randomness=dict(deterministic=True)``) for a block."""
    before = (torch.are_deterministic_algorithms_enabled(),
              torch.is_deterministic_algorithms_warn_only_enabled())
    cudnn = (torch.backends.cudnn.deterministic,
             torch.backends.cudnn.benchmark)
    torch.use_deterministic_algorithms(True, warn_only=warn_only)
    torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = \
        True, False
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before[0], warn_only=before[1])
        torch.backends.cudnn.deterministic, \
            torch.backends.cudnn.benchmark = cudnn


def _train_step_error(model: torch.nn.Module, batch: dict) -> Optional[str]:
    """A training step's error under deterministic algorithms, or None."""
    try:
        with deterministic_algorithms():
            train_step_fn(model, batch)()
    except RuntimeError as error:
        return str(error).splitlines()[0][:300]
    return None


def check_deterministic(cfg: Config, shape: Tuple[int, int],
                        device: str) -> dict:
    """Under deterministic algorithms: with detection_grad=True the zoom
    names its fixes before the first step on CUDA (CPU's grid_sample
    backward is deterministic, so it trains there); with
    detection_grad=False a whole training step runs. Where the plain
    detector itself stops under deterministic algorithms, the zoom cannot
    be blamed: that is reported, not failed."""
    batch = make_batch(shape, seed=5)
    results = {}
    for grad in (True, False):
        c = copy.deepcopy(cfg)
        c.model.data_preprocessor.detection_grad = grad
        uniform, (zoom, ) = build_models([c])
        zoom.to(device)
        results[grad] = _train_step_error(zoom, batch)
    uniform.to(device)
    plain = _train_step_error(uniform, batch)
    cuda = torch.device(device).type == 'cuda'
    named_fix = results[True] is not None and \
        'detection_grad=False' in results[True]
    first_ok = named_fix if cuda else results[True] is None
    second_ok = results[False] is None or plain is not None
    detail = (f'detection_grad=True: {results[True] or "trains"}; '
              f'detection_grad=False: {results[False] or "trains"}; '
              f'plain detector: {plain or "trains"}')
    return dict(name='deterministic=True handling',
                passed=first_ok and second_ok, detail=detail)


def run_checks(cfg: Config, shape: Tuple[int, int], device: str
               ) -> List[dict]:
    checks = []
    for name, check in (
            ('zero offsets = plain detector', check_zero_offsets),
            ('box transforms, warp, magnification = CPU',
             lambda c, s, d: check_box_transforms(s, d)),
            ('zoom gradients = CPU', check_gradients),
            ('deterministic=True handling', check_deterministic)):
        start = time.perf_counter()
        try:
            result = check(cfg, shape, device)
        except Exception as error:  # a crash is a failed check, not a stop
            result = dict(name=name, passed=False,
                          detail=f'{type(error).__name__}: {error}'[:500])
        result['seconds'] = round(time.perf_counter() - start, 2)
        checks.append(result)
        print(f"[{'PASS' if result['passed'] else 'FAIL'}] "
              f"{result['name']}: {result['detail']}", flush=True)
    return checks


# ----------------------------------------------------------------------
# 2. training
# ----------------------------------------------------------------------
#: Why a CPU run has no amp rows and no fp16 latency.
NO_CPU_HALF = (
    "mmengine's AmpOptimWrapper is GPU-only (it asserts a CUDA / NPU / MLU "
    "/ MUSA device), and bf16 autocast by hand stops in mmcv's CPU nms "
    "(expected scalar type Float but found BFloat16): the GPU run has them")


def train_run(model: torch.nn.Module, frames: Sequence[dict], iters: int,
              batch_size: int, device: str, amp: bool) -> dict:
    """``iters`` SGD steps (the configs' lr 0.01, momentum 0.9, weight
    decay 1e-4, mmdet's gradient clip 35) through ``model.train_step``,
    as mmengine's loop runs them (``amp``: mmengine's ``AmpOptimWrapper``,
    fp16 autocast and a dynamic loss scale): losses, zoom ratio, peak
    memory."""
    cuda = torch.device(device).type == 'cuda'
    if amp and not cuda:
        return dict(skipped=NO_CPU_HALF, finite=None)
    wrapper = 'AmpOptimWrapper' if amp and cuda else 'OptimWrapper'
    optim = build_optim_wrapper(model, dict(
        type=wrapper, optimizer=dict(type='SGD', lr=0.01, momentum=0.9,
                                     weight_decay=1e-4),
        clip_grad=dict(max_norm=35, norm_type=2)))
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    model.train()
    log: Dict[str, List[float]] = {}
    start = time.perf_counter()
    for it in range(iters):
        batch = collate([frames[(it * batch_size + i) % len(frames)]
                         for i in range(batch_size)])
        log_vars = model.train_step(batch, optim)
        for key, value in log_vars.items():
            log.setdefault(key, []).append(float(value.detach()) if
                                       torch.is_tensor(value) else
                                       float(value))
    if cuda:
        torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    model.eval()
    finite = all(math.isfinite(v) for vs in log.values() for v in vs)
    ratio = log.get('zoom_ratio')
    rising = None
    if ratio and len(ratio) >= 8:
        quarter = len(ratio) // 4
        rising = statistics.mean(ratio[-quarter:]) > statistics.mean(
            ratio[:quarter])
    return dict(
        iters=iters, batch_size=batch_size, optim_wrapper=wrapper,
        finite=finite, seconds_per_iter=seconds / max(iters, 1),
        loss_first=log['loss'][0], loss_last=log['loss'][-1],
        zoom_ratio_first=ratio[0] if ratio else None,
        zoom_ratio_last=ratio[-1] if ratio else None,
        zoom_ratio_rising=rising,
        peak_memory_mb=(torch.cuda.max_memory_allocated() / 2**20
                        if cuda else None))


def run_training(cfg: Config, shape: Tuple[int, int], iters: int,
                 batch_size: int, device: str) -> Dict[str, dict]:
    frames = synthetic_frames(shape, count=max(2, min(8, batch_size * 2)))
    runs = {}
    for amp in (False, True):
        if amp and torch.device(device).type != 'cuda':
            for name in ('uniform', 'zoomdet'):
                runs[f'{name}/amp'] = dict(skipped=NO_CPU_HALF, finite=None)
            print(f'[train] amp: skipped: {NO_CPU_HALF}', flush=True)
            continue
        uniform, (zoom, ) = initialised_models([cfg])
        for name, model in (('uniform', uniform), ('zoomdet', zoom)):
            key = f"{name}/{'amp' if amp else 'fp32'}"
            model.to(device)
            try:
                runs[key] = train_run(model, frames, iters, batch_size,
                                      device, amp)
            except Exception as error:
                runs[key] = dict(error=f'{type(error).__name__}: '
                                 f'{error}'[:500], finite=False)
            model.cpu()
            if torch.device(device).type == 'cuda':
                torch.cuda.empty_cache()
            print(f'[train] {key}: {_train_summary(runs[key])}', flush=True)
    return runs


def _train_summary(run: dict) -> str:
    if 'error' in run:
        return run['error']
    if 'skipped' in run:
        return f"skipped: {run['skipped']}"
    ratio = run['zoom_ratio_last']
    memory = run['peak_memory_mb']
    return (f"loss {run['loss_first']:.3f} -> {run['loss_last']:.3f}, "
            f"finite {run['finite']}, zoom ratio "
            f"{'-' if ratio is None else f'{ratio:.3f}'}, "
            f"{run['seconds_per_iter'] * 1e3:.0f} ms/iter, peak "
            f"{'-' if memory is None else f'{memory:.0f} MB'}")


def training_verdict(runs: Dict[str, dict], tiny: bool) -> List[dict]:
    """The training part as checks: finite everywhere; the zoom ratio
    rising (not judged over a dry run's few iterations)."""
    verdicts = [dict(name=f'train {k}: finite losses',
                     passed=bool(r.get('finite')),
                     detail=_train_summary(r)) for k, r in runs.items()
                if 'skipped' not in r]
    if not tiny:
        for key in ('zoomdet/fp32', 'zoomdet/amp'):
            run = runs.get(key, {})
            verdicts.append(dict(
                name=f'train {key}: zoom ratio rising',
                passed=bool(run.get('zoom_ratio_rising')),
                detail=f"{run.get('zoom_ratio_first')} -> "
                f"{run.get('zoom_ratio_last')}"))
    return verdicts


# ----------------------------------------------------------------------
# 3. Table 7
# ----------------------------------------------------------------------
def _half_autocast(device: str):
    return torch.autocast(torch.device(device).type, dtype=torch.float16)


def run_table(cfgs: Sequence[Config], names: Sequence[str],
              shape: Tuple[int, int], device: str, repeat: int,
              train_repeat: int, warmup: int) -> dict:
    uniform, zooms = build_models(cfgs)
    models = dict(uniform=uniform, **dict(zip(names, zooms)))
    for model in models.values():
        model.to(device)
    batch = make_batch(shape)
    rows = {name: count_flops(m, batch) for name, m in models.items()}

    def infer(model: torch.nn.Module, half: bool) -> Callable[[], object]:
        def step() -> object:
            with torch.no_grad(), (_half_autocast(device) if half else
                                   contextlib.nullcontext()):
                return model.test_step(copy.deepcopy(batch))
        return step

    precisions = ('fp32', 'fp16') if torch.device(device).type == 'cuda' \
        else ('fp32', )  # NO_CPU_HALF
    fns = {f'{name}/{precision}': infer(m, precision == 'fp16')
           for name, m in models.items() for precision in precisions}
    latency = time_round_robin(fns, repeat, device=device, warmup=warmup)
    train = time_round_robin(
        {name: train_step_fn(m, batch) for name, m in models.items()},
        train_repeat, device=device, warmup=warmup)
    for name, row in rows.items():
        row.update(latency_fp32_s=latency[f'{name}/fp32'],
                   latency_fp16_s=latency.get(f'{name}/fp16'),
                   train_step_s=train[name])
    base = rows['uniform']
    ratios = {name: dict(
        params_extra_M=(r['params'] - base['params']) / 1e6,
        flops_ratio=r['flops'] / base['flops'],
        latency_fp32_ratio=r['latency_fp32_s'] / base['latency_fp32_s'],
        latency_fp16_ratio=(r['latency_fp16_s'] / base['latency_fp16_s']
                            if r['latency_fp16_s'] else None),
        train_step_ratio=r['train_step_s'] / base['train_step_s'])
        for name, r in rows.items() if name != 'uniform'}
    for model in models.values():
        model.cpu()
    return dict(rows=rows, ratios=ratios, repeat=repeat,
                train_repeat=train_repeat, warmup=warmup,
                fp16=None if 'fp16' in precisions else NO_CPU_HALF)


# ----------------------------------------------------------------------
# 4. report
# ----------------------------------------------------------------------
def device_name(device: str) -> str:
    if torch.device(device).type == 'cuda':
        return torch.cuda.get_device_name(torch.device(device))
    return platform.processor() or platform.machine() or 'cpu'


def markdown(report: dict) -> str:
    lines = [f"# GPU check: {report['device_name']} ({report['device']})",
             '',
             f"torch {report['torch']}, CUDA {report['cuda']}, shape "
             f"{tuple(report['shape'])}, tiny {report['tiny']}, "
             f"{report['seconds']:.0f} s; "
             f"{'all checks passed' if report['passed'] else 'FAILED'}",
             '', '| check | result | detail |', '|---|---|---|']
    for c in report['checks']:
        detail = c['detail'].replace('|', '\\|')  # |diff| in a cell
        lines.append(f"| {c['name']} | {'pass' if c['passed'] else 'FAIL'} "
                     f'| {detail} |')
    lines += ['', '| training run | loss first -> last | zoom ratio first '
              '-> last | ms / iter | peak MB |', '|---|---|---|---|---|']
    for key, r in report['training'].items():
        if 'error' in r or 'skipped' in r:
            lines.append(f'| {key} | {_train_summary(r)} | | | |')
            continue
        zr = ('-' if r['zoom_ratio_first'] is None else
              f"{r['zoom_ratio_first']:.3f} -> {r['zoom_ratio_last']:.3f}")
        memory = '-' if r['peak_memory_mb'] is None else \
            f"{r['peak_memory_mb']:.0f}"
        lines.append(f"| {key} | {r['loss_first']:.3f} -> "
                     f"{r['loss_last']:.3f} | {zr} | "
                     f"{r['seconds_per_iter'] * 1e3:.0f} | {memory} |")
    table = report['table7']
    lines += ['', 'Table 7 (batch 1; latency: median of '
              f"{table['repeat']} alternating runs after {table['warmup']} "
              'warm-up; fp16: autocast'
              + (f"; no fp16: {table['fp16']}" if table['fp16'] else '')
              + ')', '',
              '| row | params (M) | GFLOPs | fp32 ms | x | fp16 ms | x | '
              'train step ms | x |', '|---|---|---|---|---|---|---|---|---|']
    def ms(seconds: Optional[float]) -> str:
        return '-' if seconds is None else f'{seconds * 1e3:.1f}'

    def times(ratio: Optional[float]) -> str:
        return '-' if ratio is None else f'{ratio:.3f}'

    for name, r in table['rows'].items():
        q = table['ratios'].get(name, dict(
            flops_ratio=1.0, latency_fp32_ratio=1.0,
            latency_fp16_ratio=1.0 if r['latency_fp16_s'] else None,
            train_step_ratio=1.0))
        lines.append(
            f"| {name} | {r['params'] / 1e6:.3f} | {r['flops'] / 1e9:.2f} "
            f"(x{q['flops_ratio']:.3f}) | {r['latency_fp32_s'] * 1e3:.1f} "
            f"| {q['latency_fp32_ratio']:.3f} | "
            f"{ms(r['latency_fp16_s'])} | "
            f"{times(q['latency_fp16_ratio'])} | {r['train_step_s'] * 1e3:.1f}"
            f" | {q['train_step_ratio']:.3f} |")
    return '\n'.join(lines) + '\n'


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--device', default='cuda',
                        help='cuda (default), cuda:N, or cpu')
    parser.add_argument('--tiny', action='store_true',
                        help='the dry run: a ResNet-18 model, small frames, '
                        '2 iterations')
    parser.add_argument('--out', default='outputs/gpu_check',
                        help='folder of gpu_check.json and gpu_check.md')
    parser.add_argument('--configs', nargs='+', default=DEFAULT_CONFIGS,
                        help='ZoomDet configs of one Faster R-CNN; the '
                        'first is trained')
    parser.add_argument('--names', nargs='+', default=DEFAULT_NAMES)
    parser.add_argument('--shape', type=int, nargs=2, metavar=('H', 'W'),
                        help='frame shape (default 800 1333; tiny 96 128)')
    parser.add_argument('--iters', type=int,
                        help='training iterations (default 50; tiny 2)')
    parser.add_argument('--batch-size', type=int, default=2)
    parser.add_argument('--repeat', type=int,
                        help='timed inference runs per row and precision '
                        '(default 30; tiny 2)')
    parser.add_argument('--train-repeat', type=int,
                        help='timed train steps per row (default 10; tiny 1)')
    args = parser.parse_args(argv)
    if len(args.names) != len(args.configs):
        parser.error('--names: one name per config')
    if torch.device(args.device).type == 'cuda' and \
            not torch.cuda.is_available():
        parser.error(f'--device {args.device}: no CUDA device here (torch '
                     f'{torch.__version__}); the dry run is --device cpu '
                     '--tiny')
    tiny = args.tiny
    args.shape = tuple(args.shape or (TINY_SHAPE if tiny else (800, 1333)))
    args.iters = args.iters if args.iters is not None else (2 if tiny
                                                            else 50)
    args.repeat = args.repeat or (2 if tiny else 30)
    args.train_repeat = args.train_repeat or (1 if tiny else 10)
    return args


def main(argv: Optional[Sequence[str]] = None) -> dict:
    args = parse_args(argv)
    start = time.perf_counter()
    cfgs = load_configs(args.configs, args.tiny)
    print(f'gpu_check on {args.device} ({device_name(args.device)}), shape '
          f'{args.shape}, tiny {args.tiny}', flush=True)
    checks = run_checks(cfgs[0], args.shape, args.device)
    training = run_training(cfgs[0], args.shape, args.iters,
                            args.batch_size, args.device)
    checks += training_verdict(training, args.tiny)
    table = run_table(cfgs, args.names, args.shape, args.device,
                      args.repeat, args.train_repeat,
                      warmup=1 if args.tiny else 3)
    report = dict(
        device=args.device, device_name=device_name(args.device),
        torch=torch.__version__, cuda=torch.version.cuda,
        python=sys.version.split()[0], tiny=args.tiny,
        shape=list(args.shape), configs=list(args.configs),
        names=list(args.names), checks=checks, training=training,
        table7=table, passed=all(c['passed'] for c in checks),
        seconds=time.perf_counter() - start)
    os.makedirs(args.out, exist_ok=True)
    with open(osp.join(args.out, 'gpu_check.json'), 'w') as f:
        json.dump(report, f, indent=2)
    text = markdown(report)
    with open(osp.join(args.out, 'gpu_check.md'), 'w') as f:
        f.write(text)
    print(text)
    return report


if __name__ == '__main__':
    sys.exit(0 if main()['passed'] else 1)
