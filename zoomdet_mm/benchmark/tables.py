"""The benchmark's summary, its goals and its tables.

:func:`markdown` writes a run's ``results.md``; :func:`render_tables`
renders the tables alone from a ``results.json``, and
:func:`replace_marked_block` puts them between the lines
:data:`BEGIN_MARKER` and :data:`END_MARKER` of a document
(``tools/benchmark_tables.py``), so that a re-run regenerates the text
instead of leaving it stale.
"""
import json
import statistics
from typing import Dict, List, Optional, Sequence

from .rows import COLUMNS, GENERATOR_METHODS, metric_value

BEGIN_MARKER = '<!-- benchmark-tables:begin -->'
END_MARKER = '<!-- benchmark-tables:end -->'
#: What the summary table's columns mean.
LEGEND = ('Mean ± std over seeds (std 0 for one seed); AP in points. '
          'GFLOPs and ms/image (end to end: decode, pipeline, model, '
          'unwarp; the rows alternating) are measured on the first '
          "seed's checkpoints. *train compute*: the row's iterations "
          "times its train step, as a multiple of ZoomDet's, the two "
          'steps timed in alternating order before training. *in-run '
          "s/iter* is each run's own median step: runs made at "
          "different times meet the machine at different speeds, so it "
          'does not compare rows.')


def summarize(rows: Sequence[dict], methods: Sequence[str],
              cost: Optional[Dict[str, dict]] = None,
              compute: Optional[Dict[str, float]] = None) -> dict:
    """Per method and column: mean, std (0 for one seed), min, max; the
    row's cost where measured, and its ``train_compute`` (a multiple of
    ZoomDet's, :func:`train_compute`) where given."""
    summary = {}
    for method in methods:
        mine = [r for r in rows if r['method'] == method]
        if not mine:
            continue
        columns = {c: [metric_value(r, key, scale) for r in mine]
                   for c, key, scale in COLUMNS}
        columns['s/iter'] = [r['s_per_iter'] for r in mine]
        summary[method] = {
            c: dict(mean=statistics.fmean(v),
                    std=statistics.stdev(v) if len(v) > 1 else 0.0,
                    min=min(v), max=max(v))
            for c, v in columns.items()}
        summary[method]['seeds'] = [r['seed'] for r in mine]
        summary[method]['iters'] = mine[0]['iters']
        if cost and method in cost:
            summary[method]['cost'] = cost[method]
        if compute and method in compute:
            summary[method]['train_compute'] = compute[method]
    return summary


#: The issue's goals for ZoomDet: (text, row compared with (None: an
#: absolute bound), column, bound, whether ``>=``).
GOALS = (
    ('AP_s vs uniform-matched', 'uniform-matched', 'AP_s', 4.0, True),
    ('AP vs uniform-matched', 'uniform-matched', 'AP', 2.0, True),
    ('AP_s vs random-warp', 'random-warp', 'AP_s', 3.0, True),
    ('AP75 vs uniform', 'uniform', 'AP75', 0.0, True),
    ('AP_m vs uniform', 'uniform', 'AP_m', -2.0, True),
    ('ZR_s', None, 'ZR_s', 1.5, True),
    *((f'AP_s vs {m}', m, 'AP_s', 2.0, True) for m in GENERATOR_METHODS),
)


def _quartiles(values: Optional[Sequence[float]]) -> str:
    if not values:
        return ''
    return (' (paired quartiles ' + ' / '.join(f'{q:.3f}' for q in values)
            + ')')


def goal_check(summary: dict, train_step: Optional[dict] = None
               ) -> List[str]:
    """One line per goal that the measured rows can decide (``train_step``:
    ``measure_train_ratio``'s result for uniform and ZoomDet)."""
    if 'zoomdet' not in summary:
        return []
    zoom, lines = summary['zoomdet'], []
    for text, other, column, bound, at_least in GOALS:
        if other is not None and other not in summary:
            continue
        value = zoom[column]['mean'] - (
            summary[other][column]['mean'] if other else 0.0)
        met = value >= bound if at_least else value <= bound
        sign = '+' if other else ''
        line = (f'{text}: {value:{sign}.2f} (goal >= {bound:{sign}.2f})'
                f': {"met" if met else "NOT met"}')
        if other is not None and 'train_compute' in summary[other]:
            line += (f' ({other} trained with '
                     f"{summary[other]['train_compute']:.2f}x ZoomDet's "
                     'compute)')
        lines.append(line)
    if train_step is not None:
        ratio = train_step['ratio']
        lines.append(f'train-step ratio zoomdet / uniform: {ratio:.3f}'
                     f' (goal <= 1.15): '
                     f'{"met" if ratio <= 1.15 else "NOT met"}'
                     + _quartiles(train_step.get('ratio_quartiles')))
    cost = {m: s['cost'] for m, s in summary.items() if 'cost' in s}
    if 'uniform' in cost and 'zoomdet' in cost:
        ratio = (cost['zoomdet']['ms_per_image']
                 / cost['uniform']['ms_per_image'])
        lines.append(f'inference ratio zoomdet / uniform (end to end): '
                     f'{ratio:.3f} (goal <= 1.20): '
                     f'{"met" if ratio <= 1.2 else "NOT met"}'
                     + _quartiles(cost['zoomdet'].get(
                         'ratio_to_uniform_quartiles')))
    return lines


def _cost_cells(columns: dict) -> List[str]:
    cost = columns.get('cost')
    if cost is None:
        return ['', '']
    return [f"{cost['flops'] / 1e9:.2f}", f"{cost['ms_per_image']:.0f}"]


def _names() -> List[str]:
    return [c for c, _, _ in COLUMNS] + ['s/iter']


def settings_line(settings: dict) -> str:
    """Seeds, iterations, batch, canvas, frames and machine of a run."""
    return (f"{len(settings['seeds'])} seed(s) {settings['seeds']}, "
            f"{settings['iters']} iterations (x the row's factor) of batch "
            f"{settings['batch_size']}, canvas {settings['canvas']} from "
            f"frames {settings['frame_size']}; machine: "
            f"{settings['machine']}.")


def summary_table(summary: dict) -> List[str]:
    """The lines of the per-row table: mean ± std of every column, the
    iterations, the train compute and the cost."""
    names = _names()
    lines = ['| method | iters | train compute | ' + ' | '.join(
        c if c != 's/iter' else 'in-run s/iter' for c in names)
        + ' | GFLOPs | ms/image |', '|---' * (len(names) + 5) + '|']
    for method, columns in summary.items():
        cells = [f"{columns[c]['mean']:.2f} ± {columns[c]['std']:.2f}"
                 for c in names]
        compute = columns.get('train_compute')
        lines.append(f"| {method} | {columns['iters']} | "
                     + ('' if compute is None else f'{compute:.2f}x')
                     + ' | ' + ' | '.join(cells + _cost_cells(columns))
                     + ' |')
    return lines


def runs_table(runs: Sequence[dict]) -> List[str]:
    """The lines of the per-run table: every (row, seed) run's columns."""
    names = _names()
    lines = ['| method | seed | ' + ' | '.join(names) + ' |',
             '|---' * (len(names) + 2) + '|']
    for r in runs:
        cells = [f'{metric_value(r, key, scale):.2f}'
                 for _, key, scale in COLUMNS]
        cells.append(f"{r['s_per_iter']:.3f}")
        lines.append(f"| {r['method']} | {r['seed']} | " + ' | '.join(cells)
                     + ' |')
    return lines


def markdown(summary: dict, rows: Sequence[dict], settings: dict) -> str:
    """A run's ``results.md``: the summary, the goals, the runs and the
    settings."""
    split = settings['split']
    lines = [f'# Synthetic drone benchmark, scored on the {split} split', '',
             settings_line(settings), '', LEGEND, '', *summary_table(summary)]
    lines += ['', *[f'- {g}' for g in goal_check(
        summary, settings.get('train_step'))], '',
        '## Runs', '', *runs_table(rows)]
    lines += ['', '## Settings', '', '```json',
              json.dumps(settings, indent=2), '```', '']
    return '\n'.join(lines)


def render_tables(results: dict, source: Optional[str] = None) -> str:
    """The markdown tables of a benchmark's ``results.json`` (as loaded):
    what it was run with, the summary table, the goals and the runs, for a
    document's marked block (no headings of its own).

    Args:
        results: ``settings``, ``summary``, ``runs`` and (optionally)
            ``goals``, as the benchmark writes them; without ``goals``
            they are decided again from the summary.
        source: where the results came from, named in the block's first
            line (a comment: the block is generated, not to be edited).
    """
    settings, summary = results['settings'], results['summary']
    goals = results.get('goals')
    if goals is None:
        goals = goal_check(summary, settings.get('train_step'))
    origin = f' from {source}' if source else ''
    lines = [f'<!-- generated by tools/benchmark_tables.py{origin}: '
             'edit the run, not this block -->', '',
             f"Scored on the {settings['split']} split: "
             + settings_line(settings), '', LEGEND, '',
             *summary_table(summary), '']
    if goals:
        lines += [*[f'- {g}' for g in goals], '']
    lines += ['Runs:', '', *runs_table(results['runs'])]
    return '\n'.join(lines)


def replace_marked_block(text: str, block: str,
                         begin: str = BEGIN_MARKER,
                         end: str = END_MARKER) -> str:
    """``text`` with the lines between its ``begin`` and ``end`` marker
    lines replaced by ``block`` (the markers kept, each on a line of its
    own): doing it again with the same block changes nothing.

    Raises:
        ValueError: the markers are missing, repeated or out of order
            (with the fix).
    """
    lines = text.split('\n')
    starts = [i for i, line in enumerate(lines) if line.strip() == begin]
    ends = [i for i, line in enumerate(lines) if line.strip() == end]
    if len(starts) != 1 or len(ends) != 1 or ends[0] < starts[0]:
        raise ValueError(
            f'the document needs exactly one line {begin!r} and, after '
            f'it, one line {end!r} around the generated tables; it has '
            f'{len(starts)} and {len(ends)}'
            + (' in the wrong order' if len(starts) == len(ends) == 1
               else '') + ': add (or fix) the two lines where the tables '
            'go')
    start, stop = starts[0], ends[0]
    return '\n'.join(lines[:start + 1] + [block.strip('\n')]
                     + lines[stop:])


def console_table(summary: dict) -> str:
    """The summary as a fixed-width table for the terminal."""
    names = _names()
    head = f'{"method":16s}' + ''.join(f'{n:>13s}' for n in names)
    lines = [head, '-' * len(head)]
    for method, columns in summary.items():
        cells = ''.join(
            f"{columns[c]['mean']:7.2f}±{columns[c]['std']:<5.2f}"
            for c in names)
        lines.append(f'{method:16s}{cells}')
    return '\n'.join(lines)
