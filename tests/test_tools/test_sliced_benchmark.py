"""tools/analysis/sliced_benchmark.py on a fake benchmark folder.

Two rows (``uniform``: the tiny FCOS, ``zoomdet``: its ZoomDet twin) x two
seeds (different random weights), laid out as tools/synthetic_benchmark.py
leaves a finished run: ``<row>_seed<k>/`` with ``result.json``, the config
dump and the checkpoint. Beside them, what the tool must leave alone: a row
whose name starts like a chosen one, a run scored on val, and a run still
training (no ``result.json``). The 96 x 128 tiny images are cut into 3 x 3
slices of 64 x 48 (overlap 0.25): 10 forward passes per image with the
full-image pass.
"""
import importlib
import json
import os
import os.path as osp
import statistics
import sys
from pathlib import Path
from types import ModuleType
from typing import Dict, List, Tuple

import pytest
import torch

pytest.importorskip('sahi')  # the optional extra

from tiny_configs import tiny_detector_cfg  # noqa: E402
from tiny_data import CLASSES  # noqa: E402
from zoom_helpers import build_detector, zoomdet_cfg  # noqa: E402

import zoomdet_mm  # noqa: E402,F401  (registers ZoomDetDataPreprocessor)

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
SLICING = ['--slice', '64', '48', '--overlap', '0.25']
ROWS = ('uniform', 'zoomdet')
SEEDS = (0, 1)


def _tool() -> ModuleType:
    sys.path.insert(0, osp.join(REPO, 'tools', 'analysis'))
    try:
        return importlib.import_module('sliced_benchmark')
    finally:
        sys.path.pop(0)


def _write_run(bench: Path, row: str, seed: int, cfg, split: str = 'test',
               finished: bool = True) -> None:
    """One run folder as the benchmark writes it; result.json names the
    checkpoint relative to where the benchmark ran (here: nowhere), so the
    tool must find it in the run folder."""
    run_dir = bench / f'{row}_seed{seed}'
    run_dir.mkdir(parents=True)
    cfg.dump(str(run_dir / f'tiny_{row}.py'))
    model = build_detector(cfg, seed=seed)
    torch.save({'state_dict': model.state_dict(),
                'meta': {'dataset_meta': {'classes': CLASSES}}},
               str(run_dir / 'iter_2.pth'))
    if finished:
        (run_dir / 'result.json').write_text(json.dumps(dict(
            method=row, seed=seed, split=split, iters=2,
            metrics={'coco/bbox_mAP': 0.0},
            checkpoint=f'outputs/benchmark/{row}_seed{seed}/iter_2.pth',
            key='fake')))


@pytest.fixture(scope='module')
def bench(tiny_coco: dict, tmp_path_factory: pytest.TempPathFactory
          ) -> Path:
    root = tmp_path_factory.mktemp('sliced_benchmark')
    bench = root / 'benchmark'
    cfgs = dict(uniform=tiny_detector_cfg('fcos', tiny_coco,
                                          str(root / 'work')),
                zoomdet=zoomdet_cfg('fcos', tiny_coco, str(root / 'work')))
    for row in ROWS:
        for seed in SEEDS:
            _write_run(bench, row, seed, cfgs[row])
    _write_run(bench, 'uniform-matched', 0, cfgs['uniform'])
    _write_run(bench, 'zoomdet', 2, cfgs['zoomdet'], split='val')
    _write_run(bench, 'zoomdet', 3, cfgs['zoomdet'], finished=False)
    return bench


def _main(tool: ModuleType, bench: Path, out: Path) -> dict:
    return tool.main([str(bench), '--out', str(out), *SLICING])


def _counting(tool: ModuleType, monkeypatch: pytest.MonkeyPatch
              ) -> List[Tuple[str, str]]:
    """sliced_eval.run, recording each (checkpoint, mode) it evaluates."""
    calls: List[Tuple[str, str]] = []
    run = tool.sliced_eval.run

    def counted(args):
        calls.append((args.checkpoint, 'full' if args.no_slice
                      else 'sliced'))
        return run(args)

    monkeypatch.setattr(tool.sliced_eval, 'run', counted)
    return calls


def test_table_four_rows_over_two_seeds_and_the_cache(bench, tmp_path,
                                                      monkeypatch):
    tool = _tool()
    out = tmp_path / 'sliced'
    calls = _counting(tool, monkeypatch)
    first = _main(tool, bench, out)
    # 2 rows x 2 seeds x 2 modes; the val run, the unfinished run and
    # 'uniform-matched' are not evaluated
    assert len(calls) == 8
    assert {osp.basename(osp.dirname(c)) for c, _ in calls} == {
        f'{row}_seed{seed}' for row in ROWS for seed in SEEDS}
    summary = first['summary']
    assert list(summary) == ['uniform', 'uniform + SAHI', 'zoomdet',
                             'zoomdet + SAHI']
    assert first['settings']['seeds'] == [0, 1]
    runs: Dict[Tuple[str, str], List[dict]] = {}
    for r in first['runs']:
        runs.setdefault((r['row'], r['mode']), []).append(r)
    for (row, mode), mine in runs.items():
        name = row + (' + SAHI' if mode == 'sliced' else '')
        columns = summary[name]
        assert columns['seeds'] == [0, 1]
        assert all(r['images'] == 4 for r in mine)
        # one pass per image without SAHI; 9 slices + the full pass with
        assert columns['passes']['mean'] == (1.0 if mode == 'full' else 10.0)
        assert columns['ms']['mean'] > 0
        for column, key in tool.COLUMNS:
            values = [100 * r['metrics'][key] if r['metrics'][key] >= 0
                      else -1.0 for r in mine]
            assert columns[column]['mean'] == pytest.approx(
                statistics.fmean(values))
            assert columns[column]['std'] == pytest.approx(
                statistics.stdev(values))
    # (random weights score about 0 everywhere: the spread over seeds is
    # checked on made-up numbers below)
    table = (out / 'results.md').read_text()
    for name in summary:
        assert f'| {name} | ' in table
        assert f"| {name} | {summary[name]['AP_vt']['mean']:.2f} ± " in table
    assert '| zoomdet + SAHI | 1 | ' in table  # the per-run part
    assert len(first['goals']) == 3
    assert first['goals'][0].startswith('AP_vt zoomdet + SAHI - uniform + '
                                        'SAHI: ')
    assert first['goals'][2].endswith(': met')  # the same slicing: 10 / 10
    assert json.loads((out / 'results.json').read_text()) == first

    # A rerun evaluates nothing, and gives the same table.
    caches = {p: p.stat().st_mtime_ns for p in (out / 'runs').glob('*.json')}
    assert len(caches) == 8
    calls.clear()
    second = _main(tool, bench, out)
    assert calls == []
    assert {p: p.stat().st_mtime_ns for p in caches} == caches
    assert second['summary'] == first['summary']
    assert second['runs'] == first['runs']

    # A new checkpoint (mtime) is evaluated again, in both modes.
    checkpoint = bench / 'uniform_seed1' / 'iter_2.pth'
    stamp = checkpoint.stat().st_mtime_ns + 10**9
    os.utime(checkpoint, ns=(stamp, stamp))
    third = tool.main([str(bench), '--out', str(out), '--rows', 'uniform',
                       '--seeds', '1', *SLICING])
    assert calls == [(str(checkpoint), 'full'), (str(checkpoint), 'sliced')]
    assert list(third['summary']) == ['uniform', 'uniform + SAHI']
    assert third['goals'][0].startswith('goal: needs rows')


def test_summary_spread_and_goal_lines():
    tool = _tool()

    def result(row, mode, seed, ap_vt, ap_t, passes):
        metrics = {key: 0.1 for _, key in tool.COLUMNS}
        metrics.update({'dense/AP_vt': ap_vt, 'dense/AP_t': ap_t,
                        'dense/AP_s': -1.0})
        return dict(row=row, mode=mode, seed=seed, metrics=metrics,
                    forward_passes_per_image=passes, ms_per_image_median=5.0)

    results = [result('uniform', 'sliced', 0, 0.10, 0.20, 10.0),
               result('uniform', 'sliced', 1, 0.12, 0.20, 10.0),
               result('zoomdet', 'sliced', 0, 0.14, 0.21, 10.0),
               result('zoomdet', 'sliced', 1, 0.16, 0.23, 10.0),
               result('zoomdet', 'full', 0, 0.05, 0.05, 1.0)]
    summary = tool.summarize(results, ['uniform', 'zoomdet'])
    assert list(summary) == ['uniform + SAHI', 'zoomdet', 'zoomdet + SAHI']
    assert summary['uniform + SAHI']['AP_vt']['mean'] == pytest.approx(11.0)
    assert summary['uniform + SAHI']['AP_vt']['std'] == pytest.approx(
        statistics.stdev([10.0, 12.0]))
    assert summary['zoomdet']['AP_vt']['std'] == 0.0  # one seed
    assert summary['zoomdet']['AP_s']['mean'] == -1.0  # nothing to score
    assert tool.goal_check(summary) == [
        'AP_vt zoomdet + SAHI - uniform + SAHI: +4.00 (goal >= +3.00): met',
        'AP_t zoomdet + SAHI - uniform + SAHI: +2.00 (goal >= +3.00): '
        'NOT met',
        'forward passes per image zoomdet + SAHI / uniform + SAHI: 10.00 / '
        '10.00 (goal <=): met']


def test_missing_seed_is_an_error(bench, tmp_path):
    with pytest.raises(SystemExit, match='zoomdet_seed3'):
        _tool().main([str(bench), '--out', str(tmp_path), '--seeds', '3',
                      *SLICING])
