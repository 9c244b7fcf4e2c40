"""tools/analysis/visualize_zoom.py and box_roundtrip_iou.py on the tiny set.

The tiny ZoomDet Faster R-CNN here has a ``ZoomResize`` test pipeline that
keeps a source of 3/4 of each 96 x 128 image (72 x 96, ``scale_factor``
0.75) and zooms it onto a 48 x 64 canvas, so original, source and canvas
pixels all differ and a tool that confuses two of them shows it. Its
checkpoint has a perturbed OffsetNet last convolution: a non-uniform zoom.
"""
import importlib
import json
import os.path as osp
import re
import subprocess
import sys
from types import ModuleType
from typing import Callable, Dict, List, Tuple

import cv2
import pytest
import torch
from mmdet.apis import init_detector
from mmdet.registry import DATASETS, METRICS
from mmengine.dataset import pseudo_collate
from tiny_configs import TEST_META_KEYS
from tiny_data import CLASSES
from zoom_helpers import build_detector, zoomdet_cfg

import zoomdet_mm

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOLS = osp.join(REPO, 'tools', 'analysis')
PANEL_HEIGHT = 90
TITLE_BAR, GAP = 24, 6  # zoomdet_mm.visualization.side_by_side


@pytest.fixture(scope='module')
def zoomdet_files(tiny_coco: dict,
                  tmp_path_factory: pytest.TempPathFactory) -> Dict[str, str]:
    """The tiny ZoomDet config file and a checkpoint with a non-uniform
    zoom (see the module docstring)."""
    root = tmp_path_factory.mktemp('analysis_tools')
    cfg = zoomdet_cfg('faster_rcnn', tiny_coco, str(root / 'work'))
    pipeline = [
        dict(type='LoadImageFromFile'),
        dict(type='ZoomResize', scale=(64, 48), max_source_scale=(96, 72),
             keep_ratio=True),
        dict(type='LoadAnnotations', with_bbox=True),
        dict(type='PackDetInputs',
             meta_keys=TEST_META_KEYS + ('zoom_canvas_shape', )),
    ]
    for split in ('val', 'test'):
        cfg[f'{split}_dataloader'].dataset.pipeline = pipeline
    config = str(root / 'zoomdet_tiny.py')
    cfg.dump(config)
    model = build_detector(cfg)
    generator = torch.Generator().manual_seed(0)
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    with torch.no_grad():  # offsets of about 0.08 (RMS): a few pixels
        conv.weight.normal_(0.0, 0.03, generator=generator)
    checkpoint = str(root / 'zoomdet_tiny.pth')
    torch.save({'state_dict': model.state_dict(),
                'meta': {'dataset_meta': {'classes': CLASSES}}}, checkpoint)
    return dict(config=config, checkpoint=checkpoint)


@pytest.fixture
def tool(monkeypatch: pytest.MonkeyPatch) -> Callable[[str], ModuleType]:
    """``name -> module`` of a tool script, imported from its folder."""
    monkeypatch.syspath_prepend(TOOLS)
    return importlib.import_module


def run_tool(script: str, *args: str) -> str:
    proc = subprocess.run([sys.executable, osp.join(TOOLS, script), *args],
                          capture_output=True, text=True, timeout=300,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def gt_count(tiny_coco: dict, image_ids: List[int]) -> int:
    """How many non-crowd GT boxes the tiny set has in these images."""
    with open(osp.join(tiny_coco['data_root'], tiny_coco['ann_file'])) as f:
        coco = json.load(f)
    return sum(a['image_id'] in image_ids and not a['iscrowd']
               for a in coco['annotations'])


def zoom_table(stdout: str) -> Dict[str, tuple]:
    """``size -> (boxes, mean zoom ratio or None)`` from visualize_zoom."""
    rows = re.findall(r'^(small|medium|large|all)\s+(\d+)\s+(\S+)$', stdout,
                      re.MULTILINE)
    return {name: (int(n), None if r == '-' else float(r))
            for name, n, r in rows}


def picture_width(image_hw: Tuple[int, int],
                  canvas_hw: Tuple[int, int]) -> int:
    """Four panels (original, canvas, two canvas heat maps) scaled to
    ``PANEL_HEIGHT`` with gaps between."""
    def scaled(hw: Tuple[int, int]) -> int:
        return int(round(hw[1] * PANEL_HEIGHT / hw[0]))

    return scaled(image_hw) + 3 * scaled(canvas_hw) + 3 * GAP


def test_help_of_both_tools(tool, capsys):
    for name in ('visualize_zoom', 'box_roundtrip_iou'):
        with pytest.raises(SystemExit) as exit_info:
            tool(name).main(['--help'])
        assert exit_info.value.code == 0
        assert '--config' in capsys.readouterr().out


def test_visualize_zoom_image_file_with_checkpoint(zoomdet_files, tiny_coco,
                                                   tmp_path):
    out = str(tmp_path / 'zoom.png')
    image = osp.join(tiny_coco['data_root'], tiny_coco['img_prefix'],
                     '0000.jpg')
    stdout = run_tool(
        'visualize_zoom.py', '--config', zoomdet_files['config'],
        '--checkpoint', zoomdet_files['checkpoint'], '--image', image,
        '--ann', osp.join(tiny_coco['data_root'], tiny_coco['ann_file']),
        '--score-thr', '0', '--height', str(PANEL_HEIGHT), '--out', out)
    assert 'source (72, 96) -> canvas (48, 64)' in stdout
    assert re.search(r'^predictions: \d+ with score >= 0', stdout,
                     re.MULTILINE), stdout
    table = zoom_table(stdout)
    boxes = gt_count(tiny_coco, [1])  # all tiny objects are small
    assert table['small'][0] == table['all'][0] == boxes > 0
    assert table['medium'] == table['large'] == (0, None)
    assert table['all'][1] > 0
    picture = cv2.imread(out)
    assert picture.shape == (PANEL_HEIGHT + TITLE_BAR,
                             picture_width((96, 128), (48, 64)), 3)


def test_visualize_zoom_dataset_sample_is_uniform_until_perturbed(
        zoomdet_files, tiny_coco, tool, tmp_path, capsys):
    """Without a checkpoint the OffsetNet is at its zero init: every GT box
    keeps a zoom ratio of exactly 1; --random-offsets changes that."""
    visualize = tool('visualize_zoom')
    ratios = {}
    for name, extra in (('uniform', []), ('random', ['--random-offsets',
                                                     '0.1'])):
        out = str(tmp_path / f'{name}.png')
        visualize.main(['--config', zoomdet_files['config'], '--index', '2',
                        '--height', str(PANEL_HEIGHT), '--out', out] + extra)
        table = zoom_table(capsys.readouterr().out)
        assert table['all'][0] == gt_count(tiny_coco, [3])
        ratios[name] = table['all'][1]
        assert cv2.imread(out).shape == (PANEL_HEIGHT + TITLE_BAR,
                                         picture_width((96, 128),
                                                       (48, 64)), 3)
    assert ratios['uniform'] == 1.0
    assert abs(ratios['random'] - 1.0) > 1e-3


def test_visualize_zoom_ratios_agree_with_zoom_ratio_metric(
        zoomdet_files, tool, tmp_path, capsys):
    """The printed mean zoom ratio is ZoomRatioMetric's ZR of the same
    sample: GT boxes taken to the source by the 0.75 scale factor."""
    tool('visualize_zoom').main([
        '--config', zoomdet_files['config'], '--checkpoint',
        zoomdet_files['checkpoint'], '--index', '0', '--height',
        str(PANEL_HEIGHT), '--out', str(tmp_path / 'zoom.png')])
    printed = zoom_table(capsys.readouterr().out)['all'][1]

    model = init_detector(zoomdet_files['config'],
                          zoomdet_files['checkpoint'], device='cpu')
    zoomdet_mm.attach(model)
    dataset = DATASETS.build(model.cfg.val_dataloader.dataset)
    with torch.no_grad():
        samples = model.test_step(pseudo_collate([dataset[0]]))
    metric = METRICS.build(dict(type='ZoomRatioMetric'))
    metric.process({}, [s.to_dict() for s in samples])
    expected = metric.compute_metrics(metric.results)['ZR']
    assert abs(expected - 1.0) > 1e-3  # the checkpoint zooms
    assert printed == pytest.approx(expected, abs=6e-4)


def test_box_roundtrip_iou_on_the_val_split(zoomdet_files, tiny_coco,
                                            tmp_path):
    out = str(tmp_path / 'roundtrip.png')
    stdout = run_tool('box_roundtrip_iou.py', '--config',
                      zoomdet_files['config'], '--checkpoint',
                      zoomdet_files['checkpoint'], '--split', 'val',
                      '--max-images', '3', '--out', out)
    rows = {(mode, size): row for mode, size, *row in re.findall(
        r'^(nearest|exact)\s+(small|medium|large|all)\s+(\d+)\s+(\S+)\s+'
        r'(\S+)\s+(\S+)\s+(\S+)\s+(\d+)$', stdout, re.MULTILINE)}
    assert len(rows) == 8, stdout
    boxes = gt_count(tiny_coco, [1, 2, 3])
    for mode in ('nearest', 'exact'):
        count, mean_iou, min_iou, tau, bound, below = rows[(mode, 'all')]
        assert int(count) == int(rows[(mode, 'small')][0]) == boxes
        assert rows[(mode, 'medium')][0] == rows[(mode, 'large')][0] == '0'
        assert 0 < float(min_iou) <= float(mean_iou) <= 1
        assert 0 <= float(bound) <= 1 and int(below) <= boxes
        assert float(tau) >= 0
    # The exact transform inverts the bilinear backward map: a round trip
    # lost only where the zoom pushes an image border off the canvas (boxes
    # there shrink), and far from it if original and source pixels mixed
    # (the 0.75 scale would leave most of these small boxes no overlap).
    exact, nearest = rows[('exact', 'all')], rows[('nearest', 'all')]
    assert float(exact[1]) > 0.9
    assert float(exact[1]) >= float(nearest[1])
    # Nearest corners sit on the canvas lattice, 1.5 source pixels apart.
    assert float(nearest[3]) > 0.05
    chart = cv2.imread(out)
    assert chart.shape == (400, 640, 3)


def test_zoom_cost_side_by_side(zoomdet_files, tmp_path):
    out = str(tmp_path / 'cost.png')
    stdout = run_tool('zoom_cost.py', zoomdet_files['config'], '--shape',
                      '64', '96', '--repeat', '1', '--train-repeat', '1',
                      '--out', out, '--json', str(tmp_path / 'cost.json'))
    with open(tmp_path / 'cost.json') as f:
        result = json.load(f)
    rows, ratios = result['rows'], result['ratios']
    # the twins share every weight but the offset network's
    offset_params = sum(
        p.numel() for p in build_detector_from(zoomdet_files['config'])
        .data_preprocessor.zoom_generator.offset_net.parameters())
    assert rows['zoomdet']['params'] - rows['uniform']['params'] == \
        offset_params
    assert rows['zoomdet']['flops'] > rows['uniform']['flops']
    assert 'zoomdet overhead' in stdout and ratios['latency_ratio'] > 0
    assert cv2.imread(out) is not None
    # what the timings depend on beyond the code: the allocator's settings
    assert result['allocator'] == zoomdet_mm.apis.allocator_settings()
    assert 'allocator: ' in stdout


def test_zoom_cost_puts_zoomdet_rb_beside_zoomdet(zoomdet_files, tmp_path):
    """Two configs of one detector in one run: ZoomDet and ZoomDet-rb
    (its backbone wrapped, the offsets off C3: 16 channels in the tiny
    ResNet), each against the one uniform detector."""
    from mmengine.config import Config
    cfg = Config.fromfile(zoomdet_files['config'])
    cfg.model.data_preprocessor.update(zoom_on='features', offset_net=None)
    cfg.model.backbone = dict(type='FeatureZoomBackbone', in_channels=16,
                              offset_level=1, backbone=cfg.model.backbone)
    rb_config = str(tmp_path / 'zoomdet_rb_tiny.py')
    cfg.dump(rb_config)
    stdout = run_tool('zoom_cost.py', zoomdet_files['config'], rb_config,
                      '--names', 'zoomdet', 'zoomdet-rb', '--shape', '64',
                      '96', '--repeat', '1', '--train-repeat', '1', '--out',
                      str(tmp_path / 'cost.png'), '--json',
                      str(tmp_path / 'cost.json'))
    with open(tmp_path / 'cost.json') as f:
        result = json.load(f)
    rows, by_row = result['rows'], result['ratios_by_row']
    assert list(rows) == ['uniform', 'zoomdet', 'zoomdet-rb']
    assert rows['zoomdet-rb']['params'] - rows['uniform']['params'] == \
        2 * 16 * 9 + 2
    assert by_row['zoomdet-rb']['params_extra_M'] < \
        by_row['zoomdet']['params_extra_M']
    assert rows['zoomdet-rb']['flops'] > rows['uniform']['flops']
    assert 'zoomdet-rb overhead' in stdout
    assert by_row['zoomdet-rb']['latency_ratio'] > 0


def build_detector_from(config: str):
    from mmengine.config import Config
    return build_detector(Config.fromfile(config))


def test_eval_memory_holds_no_grid_per_image_by_default(tiny_coco, tmp_path):
    """The per-image memory an evaluation keeps: with the grid released it
    is the predictions (and GT ratios), far below one grid per image."""
    spec = importlib.util.spec_from_file_location(
        'eval_memory', osp.join(TOOLS, 'eval_memory.py'))
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path))
    shape = (48, 64)
    grid_bytes = shape[0] * shape[1] * 2 * 4
    rows = {keep: tool.run(cfg, images=4, every=2, keep_grid=keep,
                           shape=shape, batch_size=2, boxes=5)
            for keep in (False, True)}
    released, kept = rows[False][-1], rows[True][-1]
    assert released['images'] == kept['images'] == 4
    assert kept['held_mb'] * tool.MB >= released['held_mb'] * tool.MB \
        + 4 * grid_bytes
    assert released['held_mb'] * tool.MB < grid_bytes


def test_field_health_counts_folds_exactly(tool):
    """A uniform or rotated grid folds nowhere; mirroring the right half
    of the columns folds exactly that half's differences."""
    folded_share = tool('field_health').folded_share  # the core's
    h, w = 6, 9
    v, u = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5,
                          indexing='ij')
    grid = torch.stack([u, v], dim=-1)
    assert folded_share(grid) == 0.0
    # a quarter turn shows the source rotated, not mirrored: no fold
    turned = torch.stack([-grid[..., 1], grid[..., 0]], dim=-1)
    assert folded_share(turned) == 0.0
    mirrored = grid.clone()
    mirrored[:, 5:, 0] = 10.0 - grid[:, 5:, 0]  # columns 5.. go right to left
    # the differences of columns 4-5 .. 7-8 (4 of 8) run backwards
    assert folded_share(mirrored) == 4 / 8
