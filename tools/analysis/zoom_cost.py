"""Cost of ZoomDet over the uniform detector, side by side in one run.

Builds the uniform detector of a config and its ZoomDet twin with the same
weights where they share them, feeds both the same image, and prints
parameters, FLOPs and latency (paper Table 8) and a training-step time.
FLOPs come from mmengine's counter: the detector's forward on the canvas,
plus, for ZoomDet, the offset network on its input (the zoom runs in the
data preprocessor, which the counter does not see by itself) and the two
bilinear warps (4 multiply-adds per output value, grid_sample being
invisible to the counter). Timing interleaves the two models and reports
medians, alternating which runs first, so slow drifts of the machine
hit both.

Example (Faster R-CNN R50-FPN at 800 x 1333, paper defaults)::

    python tools/analysis/zoom_cost.py \\
        configs/zoomdet/faster-rcnn_r50_fpn_zoomdet_1x_coco.py \\
        --shape 800 1333 --repeat 3 --train-repeat 2
"""
import argparse
import copy
import json
import os
import os.path as osp
from typing import Callable, Dict

import torch
from mmengine.config import Config
from mmengine.structures import InstanceData

from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.utils import register_all_modules

import zoomdet_mm
from zoomdet_mm.apis import count_flops, time_round_robin



def build_pair(cfg: Config):
    """(uniform, zoomdet) detectors; the uniform one shares every weight."""
    register_all_modules()
    zoom_cfg = copy.deepcopy(cfg.model)
    if zoom_cfg.data_preprocessor.type != 'ZoomDetDataPreprocessor':
        raise ValueError('give a ZoomDet config (data_preprocessor type '
                         'ZoomDetDataPreprocessor)')
    uniform_cfg = copy.deepcopy(cfg.model)
    pre = uniform_cfg.data_preprocessor
    for key in ('zoom_generator', 'offset_net', 'field', 'max_axis_zoom',
                'offset_jitter', 'box_space', 'zoom_loss', 'downsample',
                'offset_input',
                'box_transform', 'detection_grad', 'enabled'):
        pre.pop(key, None)
    pre.type = 'DetDataPreprocessor'
    if uniform_cfg.backbone.type == 'LZUBackbone':
        uniform_cfg.backbone = uniform_cfg.backbone.backbone
    for model_cfg in (zoom_cfg, uniform_cfg):  # no downloads
        model_cfg.backbone.pop('init_cfg', None)
    torch.manual_seed(0)
    zoom = MODELS.build(zoom_cfg)
    uniform = MODELS.build(uniform_cfg)
    # uniform -> zoom: LZUBackbone's load hook maps the plain backbone's
    # keys (the other way would skip them)
    zoom.load_state_dict(uniform.state_dict(), strict=False)
    zoomdet_mm.attach(zoom)
    return uniform.eval(), zoom.eval()


def make_batch(shape, n_boxes: int = 20, seed: int = 0) -> dict:
    """One image of ``shape`` (h, w) with small GT boxes, as a dataloader
    would give it (uint8 CHW, a DetDataSample with metainfo)."""
    gen = torch.Generator().manual_seed(seed)
    h, w = shape
    image = torch.randint(0, 256, (3, h, w), generator=gen,
                          dtype=torch.uint8)
    xy = torch.rand(n_boxes, 2, generator=gen) * torch.tensor([w - 40, h - 40])
    wh = 6 + torch.rand(n_boxes, 2, generator=gen) * 26
    sample = DetDataSample(metainfo=dict(
        img_shape=(h, w), ori_shape=(h, w), pad_shape=(h, w),
        scale_factor=(1.0, 1.0), img_id=0))
    sample.gt_instances = InstanceData(
        bboxes=torch.cat([xy, xy + wh], 1),
        labels=torch.zeros(n_boxes, dtype=torch.long))
    return dict(inputs=[image], data_samples=[sample])


def train_step_fn(model, batch: dict) -> Callable[[], None]:
    params = [p for p in model.parameters() if p.requires_grad]
    optim = torch.optim.SGD(params, lr=0.0)

    def step() -> None:
        model.train()
        data = model.data_preprocessor(copy.deepcopy(batch), True)
        loss, _ = model.parse_losses(model(**data, mode='loss'))
        optim.zero_grad()
        loss.backward()
        optim.step()
        model.eval()

    return step


def plot(rows: Dict[str, Dict[str, float]], path: str) -> None:
    """Side-by-side bars of each cost, uniform vs ZoomDet, as a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    keys = [('params', 1e6, 'parameters (M)'), ('flops', 1e9, 'GFLOPs'),
            ('latency_s', 1, 'latency (s)'),
            ('train_step_s', 1, 'train step (s)')]
    keys = [k for k in keys if k[0] in rows['uniform']]
    fig, axes = plt.subplots(1, len(keys), figsize=(3 * len(keys), 3))
    for ax, (key, unit, title) in zip(axes, keys):
        values = [rows[name][key] / unit for name in ('uniform', 'zoomdet')]
        ax.bar(['uniform', 'ZoomDet'], values, color=['#888888', '#d9480f'])
        ax.set_title(f'{title}\nZoomDet / uniform = '
                     f'{values[1] / values[0]:.3f}', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('config', help='a ZoomDet config')
    parser.add_argument('--shape', type=int, nargs=2, default=(800, 1333),
                        metavar=('H', 'W'), help='canvas (= source) shape')
    parser.add_argument('--repeat', type=int, default=3,
                        help='timed inference runs per model')
    parser.add_argument('--train-repeat', type=int, default=2,
                        help='timed training steps per model (0: skip)')
    parser.add_argument('--no-detection-grad', action='store_true',
                        help='ZoomDet with detection_grad=False (the zoom '
                        'loss alone trains the offset network)')
    parser.add_argument('--json', help='also write the results here')
    parser.add_argument('--out', default='outputs/zoom_cost.png',
                        help='the bar chart (PNG)')
    args = parser.parse_args(argv)

    cfg = Config.fromfile(args.config)
    if args.no_detection_grad:
        cfg.model.data_preprocessor.detection_grad = False
    uniform, zoom = build_pair(cfg)
    batch = make_batch(tuple(args.shape))
    rows = {'uniform': count_flops(uniform, batch),
            'zoomdet': count_flops(zoom, batch)}
    with torch.no_grad():
        infer = time_round_robin(
            {'uniform': lambda: uniform.test_step(copy.deepcopy(batch)),
             'zoomdet': lambda: zoom.test_step(copy.deepcopy(batch))},
            args.repeat)
        # the detectors are identical: the overhead is the preprocessing
        pre = time_round_robin(
            {'uniform': lambda: uniform.data_preprocessor(
                copy.deepcopy(batch), False),
             'zoomdet': lambda: zoom.data_preprocessor(
                 copy.deepcopy(batch), False)}, 5 * args.repeat)
    for name in rows:
        rows[name]['latency_s'] = infer[name]
        rows[name]['preprocess_s'] = pre[name]
    if args.train_repeat:
        train = time_round_robin(
            {'uniform': train_step_fn(uniform, batch),
             'zoomdet': train_step_fn(zoom, batch)}, args.train_repeat)
        for name in rows:
            rows[name]['train_step_s'] = train[name]

    u, z = rows['uniform'], rows['zoomdet']
    print(f'config: {args.config}  canvas: {tuple(args.shape)}  '
          f'threads: {torch.get_num_threads()}  repeat: {args.repeat} / '
          f'{args.train_repeat} (medians, interleaved)')
    print(f'{"":10s} {"params (M)":>11s} {"GFLOPs":>9s} {"latency s":>10s} '
          f'{"preproc s":>10s} {"train s":>9s}')
    for name, r in rows.items():
        print(f'{name:10s} {r["params"] / 1e6:11.3f} {r["flops"] / 1e9:9.2f} '
              f'{r["latency_s"]:10.3f} {r["preprocess_s"]:10.3f} '
              f'{r.get("train_step_s", float("nan")):9.3f}')
    ratios = dict(
        params_extra_M=(z['params'] - u['params']) / 1e6,
        flops_extra_pct=100 * (z['flops'] / u['flops'] - 1),
        latency_ratio=z['latency_s'] / u['latency_s'],
        # less noisy: the uniform latency plus the measured preprocessing
        # overhead, over the uniform latency
        latency_ratio_from_overhead=1 + (z['preprocess_s'] - u[
            'preprocess_s']) / u['latency_s'])
    if args.train_repeat:
        ratios['train_step_ratio'] = z['train_step_s'] / u['train_step_s']
    print('ZoomDet overhead: ' + ', '.join(
        f'{k} = {v:.3f}' for k, v in ratios.items()))
    print('goals: params_extra_M <= 0.7, flops_extra_pct <= 3.7, '
          'latency_ratio <= 1.05, train_step_ratio <= 1.10')
    os.makedirs(osp.dirname(osp.abspath(args.out)), exist_ok=True)
    plot(rows, args.out)
    print(f'chart: {args.out}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(dict(rows=rows, ratios=ratios, config=args.config,
                           shape=list(args.shape)), f, indent=2)


if __name__ == '__main__':
    main()
