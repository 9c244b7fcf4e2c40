"""mmdet's ``tools/analysis_tools/get_flops.py`` for zoom configs, the zoom
counted.

mmdet's tool calls ``model.data_preprocessor`` itself, outside the Runner
and its hooks, and then counts the detector alone: on a ZoomDet config the
preprocessor stops it (no ``BoxWarpHook``), and if it did not, the count
would leave out the zoom, which runs in the preprocessor. This drop-in
takes the same arguments, attaches the hook, and counts each image with
``zoomdet_mm.apis.count_flops`` (as ``tools/analysis/zoom_cost.py`` does):
the detector on its canvas, the zoom generator's network on its input and
each bilinear resampling. Configs without a zoom are counted as mmdet's
tool counts them. Example::

    python tools/analysis/get_flops.py \\
        configs/synthetic/fcos_r18-slim_zoomdet_512x384_synthetic-drone.py \\
        --num-images 10
"""
import argparse
import copy
import tempfile
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch
from mmengine.analysis.print_helper import _format_size
from mmengine.config import Config, DictAction
from mmengine.model import revert_sync_batchnorm
from mmengine.registry import init_default_scope
from mmengine.runner import Runner

from mmdet.registry import MODELS

from zoomdet_mm.apis import attach, count_flops, detector_flops
from zoomdet_mm.engine.box_warp import zoom_preprocessor


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description="A detector's FLOPs, a zoom's included")
    parser.add_argument('config', help='train config file path')
    parser.add_argument('--num-images', type=int, default=100,
                        help='num images of calculate model flops')
    parser.add_argument('--cfg-options', nargs='+', action=DictAction,
                        help='override some settings in the used config, '
                        'as mmdet\'s tools take them (key=value)')
    return parser.parse_args(argv)


def count(cfg: Config, num_images: int) -> Dict[str, object]:
    """Mean FLOPs over the first ``num_images`` of ``cfg``'s val set: of
    everything (``flops``) and of the detector alone (``detector_flops``);
    the parameters; the shapes of the last image."""
    init_default_scope(cfg.get('default_scope', 'mmdet'))
    cfg.val_dataloader.batch_size = 1
    loader = Runner.build_dataloader(cfg.val_dataloader)
    model = MODELS.build(cfg.model)
    if torch.cuda.is_available():
        model = model.cuda()
    model = revert_sync_batchnorm(model)
    model.eval()
    zooms = zoom_preprocessor(model) is not None
    if zooms:
        attach(model)
    totals: List[float] = []
    detector: List[float] = []
    result: Dict[str, object] = {}
    for index, batch in enumerate(loader):
        if index == num_images:
            break
        data = model.data_preprocessor(copy.deepcopy(batch), False)
        sample = data['data_samples'][0]
        result['ori_shape'] = sample.metainfo.get(
            'zoom_source_meta', {}).get('ori_shape', sample.ori_shape)
        result['pad_shape'] = sample.metainfo.get('batch_input_shape',
                                                  sample.pad_shape)
        detector.append(detector_flops(model, data))
        counted = count_flops(model, batch)
        totals.append(counted['flops'])
        result['params'] = counted['params']
    if not totals:
        raise ValueError('the val set gave no image (--num-images > 0?)')
    result.update(flops=float(np.mean(totals)),
                  detector_flops=float(np.mean(detector)), zooms=zooms,
                  images=len(totals))
    return result


def main(argv: Optional[Sequence[str]] = None) -> Dict[str, object]:
    args = parse_args(argv)
    cfg = Config.fromfile(args.config)
    cfg.work_dir = tempfile.TemporaryDirectory().name
    if args.cfg_options is not None:
        cfg.merge_from_dict(args.cfg_options)
    result = count(cfg, args.num_images)
    split_line = '=' * 30
    if result['pad_shape'] != result['ori_shape']:
        print(f'{split_line}\nUse size divisor set input shape '
              f"from {result['ori_shape']} to {result['pad_shape']}")
    print(f'{split_line}\nCompute type: dataloader: load a picture from the '
          f"dataset\nInput shape: {result['pad_shape']}\n"
          f"Flops: {_format_size(int(result['flops']))}\n"
          f"Params: {_format_size(int(result['params']))}")
    if result['zooms']:
        zoom = result['flops'] - result['detector_flops']
        print(f"of which the detector on its canvas: "
              f"{_format_size(int(result['detector_flops']))}, the zoom "
              f'(its network and resampling, which the tracer does not see):'
              f' {_format_size(int(zoom))} '
              f"({100 * zoom / result['detector_flops']:.2f} %)")
    print(split_line)
    return result


if __name__ == '__main__':
    main()
