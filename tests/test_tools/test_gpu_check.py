"""tools/gpu_check.py's CPU dry run, so that the GPU check cannot rot
before a GPU runs it: every part runs (checks, training fp32 and amp,
Table 7) on a ResNet-18 Faster R-CNN at 96 x 128, and the JSON and the
markdown table are written."""
import importlib.util
import json
import os.path as osp
from types import ModuleType

import pytest
import torch

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
SCRIPT = osp.join(REPO, 'tools', 'gpu_check.py')
CHECKS = ('zero offsets = plain detector',
          'box transforms, warp, magnification = CPU',
          'zoom gradients = CPU', 'deterministic=True handling')
RUNS = ('uniform/fp32', 'zoomdet/fp32', 'uniform/amp', 'zoomdet/amp')


def load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location('gpu_check', SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def dry_run(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp('gpu_check')
    report = load_script().main(['--device', 'cpu', '--tiny', '--out',
                                 str(out)])
    return report, out


def test_dry_run_passes_every_check(dry_run):
    report, _ = dry_run
    failed = [c for c in report['checks'] if not c['passed']]
    assert not failed, failed
    names = [c['name'] for c in report['checks']]
    assert names[:4] == list(CHECKS)
    # no amp on a CPU (gpu_check.NO_CPU_HALF): the fp32 runs are judged
    assert [f'train {run}: finite losses' for run in RUNS[:2]] == names[4:]
    assert report['passed'] and report['tiny']
    assert report['device'] == 'cpu' and report['shape'] == [96, 128]


def test_dry_run_trains_fp32_and_amp_beside_uniform(dry_run):
    training = dry_run[0]['training']
    assert list(training) == list(RUNS)
    for key in RUNS[:2]:
        run = training[key]
        assert 'error' not in run, run
        assert run['iters'] == 2 and run['finite']
        assert run['peak_memory_mb'] is None  # no CUDA
        assert run['optim_wrapper'] == 'OptimWrapper'
    for key in RUNS[2:]:  # the reason, not a silent gap
        assert 'AmpOptimWrapper' in training[key]['skipped']
    assert training['zoomdet/fp32']['zoom_ratio_last'] is not None
    assert training['uniform/fp32']['zoom_ratio_last'] is None


def test_dry_run_measures_table_7(dry_run):
    table = dry_run[0]['table7']
    assert list(table['rows']) == ['uniform', 'zoomdet', 'zoomdet-rb']
    rows, ratios = table['rows'], table['ratios']
    for row in rows.values():
        for key in ('latency_fp32_s', 'train_step_s'):
            assert row[key] > 0
        assert row['latency_fp16_s'] is None  # no fp16 on a CPU
    assert 'AmpOptimWrapper' in table['fp16']
    # the zoom's FLOPs are counted (the offset network, the resampling)
    assert ratios['zoomdet']['flops_ratio'] > 1
    assert ratios['zoomdet-rb']['flops_ratio'] > 1
    # ZoomDet-rb adds one 3x3 convolution to 2 channels off C3 (32 in
    # the dry run's ResNet-18): far fewer parameters than an OffsetNet
    assert rows['zoomdet-rb']['params'] - rows['uniform']['params'] == \
        2 * 32 * 9 + 2
    assert 0 < ratios['zoomdet-rb']['params_extra_M'] < \
        ratios['zoomdet']['params_extra_M']


def test_dry_run_writes_json_and_markdown(dry_run):
    report, out = dry_run
    with open(out / 'gpu_check.json') as f:
        assert json.load(f) == json.loads(json.dumps(report))
    text = (out / 'gpu_check.md').read_text()
    assert text.startswith('# GPU check: ')
    for name in CHECKS + ('uniform', 'zoomdet-rb', 'Table 7'):
        assert name in text
    assert 'FAIL' not in text


def test_cuda_without_a_gpu_names_the_dry_run(capsys):
    if torch.cuda.is_available():
        pytest.skip('a GPU is here: --device cuda is valid')
    with pytest.raises(SystemExit):
        load_script().parse_args(['--device', 'cuda'])
    assert '--device cpu --tiny' in capsys.readouterr().err
