"""tools/benchmark_tables.py: a document's result tables regenerated from a
tiny fake results.json, between its markers and nowhere else."""
import importlib
import json
import os.path as osp
from pathlib import Path
from types import ModuleType

import pytest

from zoomdet_mm.benchmark import (BEGIN_MARKER, END_MARKER, goal_check,
                                  replace_marked_block, summarize)

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
BEFORE = '# Benchmark\n\nProse that cites AP_s 31.8, by hand.\n\n'
AFTER = '\n\n## Notes\n\nMore prose.  \nTrailing spaces kept.\n'


def _run(method: str, seed: int, ap: float, ap_s: float, zr_s: float
         ) -> dict:
    return dict(method=method, seed=seed, s_per_iter=0.5, iters=10,
                metrics={'coco/bbox_mAP': ap, 'coco/bbox_mAP_50': ap,
                         'coco/bbox_mAP_75': ap, 'coco/bbox_mAP_s': ap_s,
                         'coco/bbox_mAP_m': -1.0, 'zoom/ZR_s': zr_s,
                         'zoom/ZR_m': -1.0, 'zoom/ZRbox_s': zr_s})


def _results(zoom_ap_s: float = 0.25) -> dict:
    runs = [_run('uniform', 0, 0.20, 0.10, 1.0),
            _run('uniform', 1, 0.22, 0.12, 1.0),
            _run('zoomdet', 0, 0.30, zoom_ap_s, 1.5),
            _run('zoomdet', 1, 0.32, zoom_ap_s + 0.02, 1.7)]
    summary = summarize(runs, ['uniform', 'zoomdet'])
    settings = dict(split='test', seeds=[0, 1], iters=10, batch_size=2,
                    canvas=[128, 96], frame_size=[320, 240],
                    machine='x86_64, 2 CPUs, no GPU', train_step=None)
    return dict(settings=settings, summary=summary, runs=runs,
                goals=goal_check(summary))


@pytest.fixture
def tool(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    monkeypatch.syspath_prepend(osp.join(REPO, 'tools'))
    return importlib.import_module('benchmark_tables')


def _files(tmp_path: Path, doc: str, zoom_ap_s: float = 0.25):
    results = tmp_path / 'results.json'
    results.write_text(json.dumps(_results(zoom_ap_s)))
    path = tmp_path / 'benchmark.md'
    path.write_text(doc)
    return str(results), path


def test_the_tables_go_between_the_markers_and_nowhere_else(tool, tmp_path):
    doc = f'{BEFORE}{BEGIN_MARKER}\nstale table\n{END_MARKER}{AFTER}'
    results, path = _files(tmp_path, doc)
    assert tool.main([results, '--doc', str(path), '--source',
                      'outputs/benchmark/results.json']) == 0
    text = path.read_text()
    assert text.startswith(f'{BEFORE}{BEGIN_MARKER}\n')
    assert text.endswith(f'\n{END_MARKER}{AFTER}')
    block = text[len(BEFORE) + len(BEGIN_MARKER):-len(END_MARKER + AFTER)]
    assert 'stale table' not in block
    assert 'from outputs/benchmark/results.json' in block
    # AP_s in points, mean ± std over the two seeds
    assert '| zoomdet | 10 |  | 31.00 ± 1.41 |' in block
    assert '| 26.00 ± 1.41 |' in block  # zoomdet's AP_s
    assert '| uniform | 1 | 22.00 |' in block  # a run's line
    assert '- ZR_s: 1.60 (goal >= 1.50): met' in block
    # again with the same results: nothing changes
    assert tool.main([results, '--doc', str(path), '--source',
                      'outputs/benchmark/results.json']) == 0
    assert path.read_text() == text
    assert tool.main([results, '--doc', str(path), '--source',
                      'outputs/benchmark/results.json', '--check']) == 0


def test_check_finds_a_stale_document_and_writes_nothing(tool, tmp_path):
    doc = f'{BEFORE}{BEGIN_MARKER}\n{END_MARKER}{AFTER}'
    results, path = _files(tmp_path, doc)
    tool.main([results, '--doc', str(path)])
    written = path.read_text()
    (tmp_path / 'newer').mkdir()
    newer, _ = _files(tmp_path / 'newer', doc, zoom_ap_s=0.30)
    assert tool.main([newer, '--doc', str(path), '--source', results,
                      '--check']) == 1
    assert path.read_text() == written


@pytest.mark.parametrize('doc, problem', [
    (BEFORE + AFTER, '0 and 0'),
    (f'{BEFORE}{BEGIN_MARKER}\n{AFTER}', '1 and 0'),
    (f'{BEFORE}{END_MARKER}\n{BEGIN_MARKER}{AFTER}', 'wrong order'),
    (f'{BEGIN_MARKER}\n{END_MARKER}\n{BEGIN_MARKER}\n{END_MARKER}\n',
     '2 and 2'),
])
def test_missing_or_wrong_markers_fail_clearly(tool, tmp_path, doc,
                                               problem):
    results, path = _files(tmp_path, doc)
    with pytest.raises(SystemExit) as error:
        tool.main([results, '--doc', str(path)])
    message = str(error.value)
    assert str(path) in message and problem in message
    assert BEGIN_MARKER in message and END_MARKER in message
    assert path.read_text() == doc


def test_results_that_are_not_the_benchmarks_fail_clearly(tool, tmp_path):
    doc = f'{BEGIN_MARKER}\n{END_MARKER}\n'
    _, path = _files(tmp_path, doc)
    run = tmp_path / 'result.json'
    run.write_text(json.dumps(_run('uniform', 0, 0.2, 0.1, 1.0)))
    with pytest.raises(SystemExit, match='not a benchmark results.json'):
        tool.main([str(run), '--doc', str(path)])
    with pytest.raises(SystemExit, match='does not exist'):
        tool.main([str(tmp_path / 'none.json'), '--doc', str(path)])
    assert path.read_text() == doc


def test_replace_marked_block_keeps_indented_markers_and_crlf_outside():
    text = f'a\r\n  {BEGIN_MARKER}\nold\n{END_MARKER}  \r\nb\r\n'
    out = replace_marked_block(text, '\nnew\n')
    assert out == f'a\r\n  {BEGIN_MARKER}\nnew\n{END_MARKER}  \r\nb\r\n'
