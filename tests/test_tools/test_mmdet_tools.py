"""mmdet's own tools, unchanged, on the synthetic ZoomDet config.

Each tool's ``main`` runs in this process (imported from mmdet's
``.mim/tools`` folder, ``sys.argv`` set) on
``configs/synthetic/fcos_r18-slim_zoomdet_512x384_synthetic-drone.py`` made
tiny: synthetic drone frames of 320 x 240 (the original image), a
``ZoomResize`` source of 256 x 192 and a canvas of 128 x 96, so original,
source and canvas pixels all differ and a tool that confuses two of them
shows it. The weights are random, with a perturbed OffsetNet last
convolution (a non-uniform zoom). Each tool either works, or fails with a
message that names the plugin's equivalent, and the test says which.
"""
import copy
import importlib.util
import os
import os.path as osp
import pickle
import sys
from types import ModuleType
from typing import Dict, List

import cv2
import mmdet
import pytest
import torch
from mmengine.config import Config
from mmengine.runner import Runner

import zoomdet_mm
from zoomdet_mm.datasets import SyntheticDroneSpec, make_synthetic_drone

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
CONFIG = osp.join(REPO, 'configs', 'synthetic',
                  'fcos_r18-slim_zoomdet_512x384_synthetic-drone.py')
MMDET_TOOLS = osp.join(osp.dirname(mmdet.__file__), '.mim', 'tools')
PLUGIN_TOOLS = osp.join(REPO, 'tools', 'analysis')
ORIGINAL = (240, 320)  # (h, w) of the frames on disk
# test.py's pictures: the GT and the predictions side by side, each of the
# original image's size
SIDE_BY_SIDE = (ORIGINAL[0], 2 * ORIGINAL[1])
SOURCE = (192, 256)  # ZoomResize's source
CANVAS = (96, 128)  # what the detector sees


def load_tool(path: str) -> ModuleType:
    """A tool script as a fresh module (its ``main`` not run)."""
    name = 'tool_' + osp.splitext(osp.basename(path))[0]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_main(monkeypatch: pytest.MonkeyPatch, path: str, *args: str):
    """mmdet's way of running a tool: ``main()`` parsing ``sys.argv``."""
    module = load_tool(path)
    monkeypatch.setattr(sys, 'argv', [path, *args])
    return module.main()


def tiny_pipeline(pipeline: List[dict]) -> List[dict]:
    for step in pipeline:
        if step['type'] == 'ZoomResize':
            step.update(scale=CANVAS[::-1], max_source_scale=SOURCE[::-1])
    return pipeline


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Dict[str, str]:
    """The tiny synthetic config file, its data and a checkpoint with a
    non-uniform zoom."""
    root = tmp_path_factory.mktemp('mmdet_tools')
    data = str(root / 'data')
    make_synthetic_drone(data, spec=SyntheticDroneSpec(
        num_train=2, num_val=2, num_test=2, width=ORIGINAL[1],
        height=ORIGINAL[0]), progress=False, workers=1)
    cfg = Config.fromfile(CONFIG)
    for split in ('train', 'val', 'test'):
        loader = cfg[f'{split}_dataloader']
        loader.update(num_workers=0, persistent_workers=False,
                      batch_size=2 if split == 'train' else 1)
        loader.dataset.data_root = data + '/'
        tiny_pipeline(loader.dataset.pipeline)
    tiny_pipeline(cfg.tta_pipeline)
    for split in ('val', 'test'):
        for metric in cfg[f'{split}_evaluator']:
            if 'ann_file' in metric:
                metric.ann_file = osp.join(data, 'annotations',
                                           f'{split}.json')
    cfg.train_cfg.update(max_iters=2, val_interval=100, val_begin=100)
    cfg.default_hooks.logger.interval = 1
    cfg.default_hooks.checkpoint.interval = 2
    cfg.model.test_cfg.score_thr = 0.0  # random weights score low
    config = str(root / 'zoomdet_synthetic_tiny.py')
    cfg.dump(config)

    from mmdet.registry import MODELS
    from mmdet.utils import register_all_modules
    register_all_modules()
    torch.manual_seed(0)
    model = MODELS.build(cfg.model)
    model.init_weights()
    conv = model.data_preprocessor.zoom_generator.offset_net.offset_conv
    with torch.no_grad():  # a non-uniform zoom of a few pixels
        conv.weight.normal_(0.0, 0.03,
                            generator=torch.Generator().manual_seed(0))
    checkpoint = str(root / 'zoomdet_synthetic_tiny.pth')
    torch.save({'state_dict': model.state_dict(),
                'meta': {'dataset_meta': {
                    'classes': ('swimmer', 'boat', 'buoy')}}}, checkpoint)
    return dict(config=config, checkpoint=checkpoint, data=data,
                root=str(root))


def unique(name: str) -> str:
    """A Runner's ``experiment_name``: runners named alike share one
    MessageHub and visualizer."""
    return f'experiment_name={name}_{os.getpid()}'


# ----------------------------------------------------------------------
# analysis_tools/get_flops.py: the drop-in
# ----------------------------------------------------------------------
def test_get_flops_names_the_drop_in_which_counts_the_zoom(
        synthetic, monkeypatch, capsys):
    """mmdet's get_flops calls the preprocessor outside the Runner: the
    plugin's error names tools/analysis/get_flops.py, which counts what
    zoom_cost.py counts (count_flops: the detector on its canvas, the
    offset network, the resampling)."""
    with pytest.raises(RuntimeError, match='tools/analysis/get_flops.py'):
        run_main(monkeypatch, osp.join(MMDET_TOOLS, 'analysis_tools',
                                       'get_flops.py'),
                 synthetic['config'], '--num-images', '1')
    result = load_tool(osp.join(PLUGIN_TOOLS, 'get_flops.py')).main(
        [synthetic['config'], '--num-images', '1'])
    out = capsys.readouterr().out
    assert 'Flops:' in out and 'the zoom' in out
    assert tuple(result['pad_shape']) == CANVAS
    assert tuple(result['ori_shape']) == ORIGINAL

    from mmdet.apis import init_detector
    from zoom_helpers import first_batch
    from zoomdet_mm.apis import count_flops
    model = init_detector(synthetic['config'], device='cpu')
    zoomdet_mm.attach(model)
    batch = first_batch(model.cfg, 'val', batch_size=1)
    expected = count_flops(model, batch)
    assert result['flops'] == pytest.approx(expected['flops'])
    assert result['params'] == expected['params']
    assert result['flops'] > result['detector_flops'] > 0


# ----------------------------------------------------------------------
# analysis_tools/benchmark.py: the drop-in for --task inference
# ----------------------------------------------------------------------
BENCHMARK_ARGS = ('--max-iter', '2', '--num-warmup', '1', '--log-interval',
                  '1')


@pytest.fixture
def psutil_or_stub(monkeypatch):
    """mmdet.utils.benchmark cannot be imported without psutil
    (requirements/runtime.txt), which it uses to print memory only: where
    it is missing, a stub answers with zeros."""
    if importlib.util.find_spec('psutil') is not None:
        return
    from types import SimpleNamespace
    memory = SimpleNamespace(uss=0, pss=0, used=0)
    process = SimpleNamespace(memory_full_info=lambda: memory,
                              children=lambda: [])
    stub = ModuleType('psutil')
    stub.Process = lambda *args: process
    stub.virtual_memory = lambda: memory
    monkeypatch.setitem(sys.modules, 'psutil', stub)
    for name in ('mmdet.utils.benchmark', ):
        monkeypatch.delitem(sys.modules, name, raising=False)


@pytest.mark.parametrize('task', ['dataloader', 'dataset'])
def test_benchmark_data_tasks_work(synthetic, psutil_or_stub, monkeypatch,
                                   capsys, task):
    """The data benchmarks build no model: mmdet's tool as it is."""
    run_main(monkeypatch, osp.join(MMDET_TOOLS, 'analysis_tools',
                                   'benchmark.py'), synthetic['config'],
             '--task', task, *BENCHMARK_ARGS)
    captured = capsys.readouterr()  # printed, or logged by MMLogger
    assert 'Overall fps' in captured.out + captured.err


@pytest.fixture
def cuda_calls_on_cpu(monkeypatch):
    """mmdet's inference benchmark is CUDA-only (``model.cuda()``,
    ``torch.cuda.synchronize``); on a CPU machine these become no-ops, so
    that what follows is the plugin's behaviour."""
    if torch.cuda.is_available():
        return
    import mmdet.utils.benchmark as benchmark
    from mmengine.model import BaseDataPreprocessor, BaseModel
    for cls in (torch.nn.Module, BaseModel, BaseDataPreprocessor):
        monkeypatch.setattr(cls, 'cuda', lambda self, *args, **kwargs: self)
    monkeypatch.setattr(torch.cuda, 'synchronize', lambda *args: None)
    monkeypatch.setattr(benchmark, 'get_max_cuda_memory', lambda *args: 0)


def test_benchmark_inference_names_the_drop_in_which_runs(
        synthetic, psutil_or_stub, monkeypatch, cuda_calls_on_cpu):
    args = (synthetic['config'], '--checkpoint', synthetic['checkpoint'],
            '--task',
            'inference', *BENCHMARK_ARGS)
    with pytest.raises(RuntimeError, match='tools/analysis/benchmark.py'):
        run_main(monkeypatch, osp.join(MMDET_TOOLS, 'analysis_tools',
                                       'benchmark.py'), *args)
    results = load_tool(osp.join(PLUGIN_TOOLS, 'benchmark.py')).main(
        list(args))
    assert results['avg_fps'] > 0 and len(results['fps_list']) == 1


# ----------------------------------------------------------------------
# analysis_tools/browse_dataset.py: works, shows the zoom's source
# ----------------------------------------------------------------------
def test_browse_dataset_shows_the_source_before_the_zoom(synthetic,
                                                         monkeypatch,
                                                         tmp_path):
    """The training pipeline's output is ZoomResize's source with its GT
    boxes: the picture has the source's size, neither the original's nor
    the canvas' (the zoom runs later, in the preprocessor; the plugin's
    tools/analysis/visualize_zoom.py shows it)."""
    out = tmp_path / 'browse'
    run_main(monkeypatch, osp.join(MMDET_TOOLS, 'analysis_tools',
                                   'browse_dataset.py'),
             synthetic['config'], '--output-dir', str(out), '--not-show')
    pictures = sorted(os.listdir(out))
    assert len(pictures) == 2  # the two training frames
    for name in pictures:
        assert cv2.imread(str(out / name)).shape[:2] == SOURCE


# ----------------------------------------------------------------------
# test.py --show-dir / --out, and the tools that read its pickle
# ----------------------------------------------------------------------
def find_files(folder: str, *endings: str) -> List[str]:
    return sorted(osp.join(d, f) for d, _, files in os.walk(folder)
                  for f in files if f.endswith(endings))


def find_pictures(folder: str) -> List[str]:
    return find_files(folder, '.jpg', '.png')


@pytest.fixture(scope='module')
def tested(synthetic) -> Dict[str, str]:
    """mmdet's test.py with --show-dir and --out on the test split."""
    work = osp.join(synthetic['root'], 'test_work')
    out = osp.join(work, 'results.pkl')
    with pytest.MonkeyPatch.context() as patch:
        run_main(patch, osp.join(MMDET_TOOLS, 'test.py'), synthetic['config'],
                 synthetic['checkpoint'], '--work-dir', work, '--out', out,
                 '--show-dir', 'vis', '--cfg-options', unique('test'),
                 'default_hooks.visualization.score_thr=0.0')
    return dict(work=work, out=out)


def test_test_py_draws_and_dumps_in_original_pixels(synthetic, tested):
    pictures = [p for p in find_pictures(tested['work'])
                if f'{os.sep}vis{os.sep}' in p]
    assert len(pictures) == 2  # the two test frames
    for path in pictures:
        assert cv2.imread(path).shape[:2] == SIDE_BY_SIDE
    with open(tested['out'], 'rb') as f:
        results = pickle.load(f)
    assert len(results) == 2
    for result in results:
        assert tuple(result['ori_shape']) == ORIGINAL
        boxes = result['pred_instances']['bboxes']
        assert len(boxes) > 0
        # beyond the source's 256 px: original pixels, not the source's
        assert boxes[:, 2].max() > SOURCE[1]
        assert boxes[:, 2].max() <= ORIGINAL[1] + 1e-3
        assert boxes[:, 3].max() <= ORIGINAL[0] + 1e-3


def test_confusion_matrix_on_the_pickle(synthetic, tested, monkeypatch,
                                        tmp_path):
    run_main(monkeypatch, osp.join(MMDET_TOOLS, 'analysis_tools',
                                   'confusion_matrix.py'),
             synthetic['config'], tested['out'], str(tmp_path),
             '--score-thr', '0.0')
    assert osp.isfile(tmp_path / 'confusion_matrix.png')


def test_analyze_results_on_the_pickle(synthetic, tested, monkeypatch,
                                       tmp_path):
    run_main(monkeypatch, osp.join(MMDET_TOOLS, 'analysis_tools',
                                   'analyze_results.py'),
             synthetic['config'], tested['out'], str(tmp_path),
             '--topk', '1', '--show-score-thr', '0.0')
    pictures = find_pictures(str(tmp_path))
    assert pictures
    for path in pictures:
        assert cv2.imread(path).shape[:2] == ORIGINAL


def test_test_py_tta_draws_in_original_pixels(synthetic, monkeypatch,
                                              tmp_path):
    """--tta wraps the detector in DetTTAModel (the config's
    tta_pipeline: flipped and not); the hook maps each view back to the
    original image before the merge."""
    work = str(tmp_path / 'tta')
    out = str(tmp_path / 'tta.pkl')
    run_main(monkeypatch, osp.join(MMDET_TOOLS, 'test.py'),
             synthetic['config'], synthetic['checkpoint'], '--tta',
             '--work-dir', work, '--out', out, '--show-dir', 'vis',
             '--cfg-options', unique('tta'),
             'default_hooks.visualization.score_thr=0.0')
    pictures = find_pictures(work)
    assert len(pictures) == 2
    for path in pictures:
        assert cv2.imread(path).shape[:2] == SIDE_BY_SIDE
    with open(out, 'rb') as f:
        results = pickle.load(f)
    for result in results:
        boxes = result['pred_instances']['bboxes']
        assert len(boxes) > 0 and boxes[:, 2].max() > SOURCE[1]
        assert boxes[:, 2].max() <= ORIGINAL[1] + 1e-3


def test_test_py_tta_default_pipeline_names_the_canvas_key(
        synthetic, monkeypatch, tmp_path):
    """Without a tta_pipeline of its own, test.py --tta replaces the last
    transform by a PackDetInputs without 'zoom_canvas_shape': the zoom
    would run on a canvas as large as the source. BoxWarpHook says so."""
    cfg = Config.fromfile(synthetic['config']).to_dict()
    del cfg['tta_pipeline']
    config = str(tmp_path / 'no_tta_pipeline.py')
    Config(cfg).dump(config)
    with pytest.raises(ValueError, match="'zoom_canvas_shape'"):
        run_main(monkeypatch, osp.join(MMDET_TOOLS, 'test.py'), config,
                 synthetic['checkpoint'], '--tta', '--work-dir',
                 str(tmp_path / 'work'), '--cfg-options',
                 unique('tta_default'))


# ----------------------------------------------------------------------
# DetInferencer
# ----------------------------------------------------------------------
def test_det_inferencer_draws_in_original_pixels_after_attach(synthetic,
                                                              tmp_path):
    from mmdet.apis import DetInferencer
    inferencer = DetInferencer(model=synthetic['config'],
                               weights=synthetic['checkpoint'],
                               device='cpu', show_progress=False)
    image = osp.join(synthetic['data'], 'test',
                     sorted(os.listdir(osp.join(synthetic['data'],
                                                'test')))[0])
    with pytest.raises(RuntimeError, match='zoomdet_mm.attach'):
        inferencer(image, return_vis=True)
    zoomdet_mm.attach(inferencer.model)
    result = inferencer(image, out_dir=str(tmp_path), return_vis=True,
                        pred_score_thr=0.0, no_save_pred=False)
    assert result['visualization'][0].shape[:2] == ORIGINAL
    boxes = torch.tensor(result['predictions'][0]['bboxes'])
    assert len(boxes) > 0 and boxes[:, 2].max() > SOURCE[1]
    assert boxes[:, 2].max() <= ORIGINAL[1] + 1e-3
    saved = find_pictures(str(tmp_path / 'vis'))
    assert len(saved) == 1 and cv2.imread(saved[0]).shape[:2] == ORIGINAL


# ----------------------------------------------------------------------
# train.py --resume / --amp
# ----------------------------------------------------------------------
def test_train_py_resumes_with_the_offset_network(synthetic, monkeypatch,
                                                  tmp_path):
    """--resume goes on from the last checkpoint, the offset network and
    the optimizer state included. The first run has a paramwise_cfg:
    BoxWarpHook logs one line of counts, not a line per parameter."""
    work = str(tmp_path / 'train')
    train = osp.join(MMDET_TOOLS, 'train.py')
    paramwise = 'optim_wrapper.paramwise_cfg.bias_decay_mult=0.0'
    run_main(monkeypatch, train, synthetic['config'], '--work-dir', work,
             '--cfg-options', unique('train'), paramwise)
    first = torch.load(osp.join(work, 'iter_2.pth'), map_location='cpu')
    logs = [p for p in find_files(work, '.log')]
    assert len(logs) == 1
    with open(logs[0]) as f:
        text = f.read()
    assert 'paramwise_options -- ' not in text
    summary = [line for line in text.splitlines()
               if 'paramwise_options: ' in line]
    assert len(summary) == 1 and 'weight_decay=0.0 on ' in summary[0]
    run_main(monkeypatch, train, synthetic['config'], '--work-dir', work,
             '--resume', '--cfg-options', unique('resume'), paramwise,
             'train_cfg.max_iters=3', 'default_hooks.checkpoint.interval=1')
    assert not osp.exists(osp.join(work, 'iter_1.pth'))  # resumed at 2
    last = torch.load(osp.join(work, 'iter_3.pth'), map_location='cpu')
    assert last['meta']['iter'] == 3
    key = next(k for k in first['state_dict']
               if k.startswith('data_preprocessor.zoom_generator.'))
    assert key in last['state_dict']
    assert last['optimizer']['state']  # the optimizer state came along


def test_train_py_amp(synthetic, monkeypatch, tmp_path):
    """--amp makes the optimizer wrapper mmengine's AmpOptimWrapper, which
    mmengine allows on a GPU only: on a CPU it stops with its own message
    (the zoom is never reached). On a GPU it trains; tools/gpu_check.py
    trains with it there."""
    args = [synthetic['config'], '--amp', '--work-dir',
            str(tmp_path / 'amp'), '--cfg-options', unique('amp')]
    train = osp.join(MMDET_TOOLS, 'train.py')
    if torch.cuda.is_available():
        run_main(monkeypatch, train, *args)
        assert osp.isfile(tmp_path / 'amp' / 'iter_2.pth')
    else:
        with pytest.raises(AssertionError, match='only available'):
            run_main(monkeypatch, train, *args)
