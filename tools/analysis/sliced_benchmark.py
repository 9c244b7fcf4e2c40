"""Does the zoom add to sliced inference (the paper's Table 3 question)?

Reads a folder written by ``tools/synthetic_benchmark.py`` (each finished
run is ``<row>_seed<k>/`` with ``result.json``, its config dump ``*.py``
and its final checkpoint) and, for each chosen row and seed, runs
``tools/analysis/sliced_eval.py``'s ``run`` twice on the split the run was
scored on: one full-image pass per image (the row as the benchmark scored
it) and sliced inference (SAHI: ``--slice`` windows overlapping by
``--overlap``, plus a full-image pass unless ``--no-full-pass``, merged by
``--merge``). The annotation file and the image folder come from the run's
own config (``test_dataloader.dataset``), so each run sees its own data.

Each (row, seed, mode) result is cached as JSON under ``--out/runs/``,
keyed by the checkpoint (path and mtime), the config dump, the annotation
file and every sliced_eval setting: a rerun, or one with a seed more,
evaluates only what is new. Writes ``--out/results.json`` and
``--out/results.md``: rows ``<row>`` and ``<row> + SAHI`` with mean ± std
over seeds of AP, AP50, AP_vt, AP_t, AP_s (``dense/``: AP at the largest
``--max-dets``, AI-TOD's area ranges) and COCO's AP (``coco/bbox_mAP``,
maxDets 100), forward passes per image and ms/image (each run's median),
then the issue's goal: ZoomDet + SAHI beats uniform + SAHI by >= 3 points
on AP_vt and on AP_t, with no more forward passes per image.

Example (after ``make benchmark``)::

    python tools/analysis/sliced_benchmark.py outputs/benchmark \\
        --rows uniform zoomdet --out outputs/sliced
"""
import argparse
import glob
import hashlib
import json
import os
import os.path as osp
import platform
import re
import statistics
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

from mmengine.config import Config

from zoomdet_mm.apis import sliced_eval  # run() and its options

ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
#: Bumped when what a cached run means changes: older caches are redone.
CACHE_VERSION = 1
#: The two modes of each row: (name, suffix of the table row).
MODES: Tuple[Tuple[str, str], ...] = (('full', ''), ('sliced', ' + SAHI'))
#: Reported columns: (name, key in sliced_eval's metrics), in points.
COLUMNS: Tuple[Tuple[str, str], ...] = (
    ('AP', 'dense/AP'), ('AP50', 'dense/AP50'), ('AP_vt', 'dense/AP_vt'),
    ('AP_t', 'dense/AP_t'), ('AP_s', 'dense/AP_s'),
    ('AP_coco', 'coco/bbox_mAP'))
#: The issue's goal: (column, at least this many points over the baseline).
GOALS: Tuple[Tuple[str, float], ...] = (('AP_vt', 3.0), ('AP_t', 3.0))
GOAL_ROWS = ('zoomdet + SAHI', 'uniform + SAHI')


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split('\n\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n\n'.join(__doc__.split('\n\n')[1:]))
    parser.add_argument('benchmark', nargs='?', default='outputs/benchmark',
                        help='a tools/synthetic_benchmark.py --out folder')
    parser.add_argument('--rows', nargs='+', default=['uniform', 'zoomdet'],
                        help='benchmark rows (the <row> of <row>_seed<k>)')
    parser.add_argument('--seeds', type=int, nargs='+',
                        help='default: the seeds every row has finished')
    parser.add_argument('--split', default='test',
                        help='only runs scored on this split (result.json '
                        '"split")')
    parser.add_argument('--slice', type=int, nargs=2, default=(768, 576),
                        metavar=('W', 'H'), help='slice size in frame pixels')
    parser.add_argument('--overlap', type=float, default=0.2,
                        help='overlap of neighbouring slices (fraction)')
    parser.add_argument('--full-pass', action=argparse.BooleanOptionalAction,
                        default=True, help='add a full-image pass to the '
                        'slices')
    # The next options are sliced_eval's, passed on as they are.
    parser.add_argument('--merge', choices=sorted(sliced_eval.MERGES),
                        default='nms', help='merge of the slices\' boxes')
    parser.add_argument('--match-metric', choices=('iou', 'ios'),
                        default='iou', help='overlap measure of the merge')
    parser.add_argument('--match-threshold', type=float, default=0.5,
                        help='boxes overlapping more are merged')
    parser.add_argument('--class-agnostic', action='store_true',
                        help='merge boxes of different classes too')
    parser.add_argument('--score-thr', type=float, default=0.0,
                        help='drop predictions below it before the merge')
    parser.add_argument('--max-dets', type=int, nargs='+',
                        default=[1, 10, 100, 500],
                        help='DenseCocoMetric budgets; the largest caps '
                        'the boxes kept per image')
    parser.add_argument('--max-images', type=int,
                        help='score only the first N images (a quick look)')
    parser.add_argument('--device', default='cpu', help='e.g. cuda:0')
    parser.add_argument('--cfg-options', nargs='+', default=[],
                        metavar='KEY=VALUE',
                        help='overrides of every run\'s config, passed to '
                        'sliced_eval as they are')
    parser.add_argument('--out', default='outputs/sliced',
                        help='cache (runs/) and the table')
    return parser.parse_args(argv)


# ----------------------------------------------------------------------
# the benchmark's runs
# ----------------------------------------------------------------------
def _existing(path: str, *bases: str) -> str:
    """``path`` if absolute, else the first of ``bases`` joined with it
    that exists (the benchmark writes paths relative to where it ran,
    normally the repository root); as given when none does."""
    if osp.isabs(path):
        return path
    for base in bases:
        if osp.exists(osp.join(base, path)):
            return osp.join(base, path)
    return path


def find_runs(benchmark: str, rows: Sequence[str], split: str
              ) -> Dict[str, Dict[int, dict]]:
    """Finished runs per row and seed: ``result.json`` + its run folder,
    checkpoint and config dump; runs scored on another split are left
    out (with a note)."""
    runs: Dict[str, Dict[int, dict]] = {row: {} for row in rows}
    for row in rows:
        pattern = osp.join(glob.escape(benchmark), f'{glob.escape(row)}_seed*',
                           'result.json')
        for path in sorted(glob.glob(pattern)):
            run_dir = osp.dirname(path)
            match = re.fullmatch(re.escape(row) + r'_seed(\d+)',
                                 osp.basename(run_dir))
            if match is None:  # e.g. 'uniform-matched' is not 'uniform'
                continue
            with open(path) as f:
                result = json.load(f)
            if result.get('split') != split:
                print(f'{run_dir}: scored on {result.get("split")}, not '
                      f'{split}: left out', flush=True)
                continue
            configs = sorted(glob.glob(osp.join(glob.escape(run_dir),
                                                '*.py')))
            if len(configs) != 1:
                raise SystemExit(f'{run_dir}: expected one config dump '
                                 f'(*.py), found {configs}')
            # The run folder is the work dir the checkpoint was written to;
            # the path in result.json is relative to where the benchmark ran.
            checkpoint = osp.join(run_dir, osp.basename(result['checkpoint']))
            if not osp.isfile(checkpoint):
                checkpoint = _existing(result['checkpoint'], os.getcwd(),
                                       ROOT)
            runs[row][int(match.group(1))] = dict(
                row=row, seed=int(match.group(1)), run_dir=run_dir,
                config=configs[0], checkpoint=checkpoint)
    return runs


def scored_data(config: str) -> Tuple[str, str]:
    """The annotation file and image folder of the config's test
    dataloader: what the benchmark scored (its ``--split`` made that
    dataloader the val one when it scored val)."""
    dataset = Config.fromfile(config).test_dataloader.dataset
    root = dataset.get('data_root') or ''
    ann = osp.join(root, dataset.ann_file)
    img_dir = osp.join(root, dataset.get('data_prefix', {}).get('img', ''))
    return (_existing(ann, os.getcwd(), ROOT),
            _existing(img_dir, os.getcwd(), ROOT))


# ----------------------------------------------------------------------
# evaluating, cached
# ----------------------------------------------------------------------
def sliced_eval_argv(run: dict, mode: str, args: argparse.Namespace,
                     ann: str, img_dir: str, out: str) -> List[str]:
    """sliced_eval's command line for one run in one mode."""
    argv = [run['config'], run['checkpoint'], '--ann', ann, '--img-dir',
            img_dir, '--score-thr', str(args.score_thr), '--max-dets',
            *map(str, args.max_dets), '--device', args.device, '--out', out]
    if mode == 'full':
        argv.append('--no-slice')
    else:
        argv += ['--slice', *map(str, args.slice), '--overlap',
                 str(args.overlap), '--merge', args.merge, '--match-metric',
                 args.match_metric, '--match-threshold',
                 str(args.match_threshold),
                 '--full-pass' if args.full_pass else '--no-full-pass']
        if args.class_agnostic:
            argv.append('--class-agnostic')
    if args.max_images is not None:
        argv += ['--max-images', str(args.max_images)]
    if args.cfg_options:
        argv += ['--cfg-options', *args.cfg_options]
    return argv


def _file_stamp(path: str) -> List[object]:
    return [osp.abspath(path), os.stat(path).st_mtime_ns]


def cache_key(run: dict, ann: str, argv: Sequence[str]) -> str:
    """What a cached result depends on: the checkpoint, config dump and
    annotation file (path and mtime) and sliced_eval's whole command
    line (minus ``--out``, which is the cache file itself)."""
    text = json.dumps(dict(
        version=CACHE_VERSION, argv=list(argv[:argv.index('--out')]),
        checkpoint=_file_stamp(run['checkpoint']),
        config=_file_stamp(run['config']), ann=_file_stamp(ann)))
    return hashlib.sha1(text.encode()).hexdigest()


def evaluate(run: dict, mode: str, args: argparse.Namespace) -> dict:
    """sliced_eval's result for one run and mode, from the cache when its
    key matches, else computed in-process and cached."""
    path = osp.join(args.out, 'runs',
                    f"{run['row']}_seed{run['seed']}_{mode}.json")
    ann, img_dir = scored_data(run['config'])
    argv = sliced_eval_argv(run, mode, args, ann, img_dir, path)
    key = cache_key(run, ann, argv)
    label = f"{run['row']}{dict(MODES)[mode]} seed {run['seed']}"
    if osp.isfile(path):
        with open(path) as f:
            done = json.load(f)
        if done.get('key') == key:
            print(f'{label}: reusing {path}', flush=True)
            return done
    print(f'{label}: evaluating {run["checkpoint"]}', flush=True)
    start = time.time()
    result = sliced_eval.run(sliced_eval.parse_args(argv))
    result.update(row=run['row'], seed=run['seed'], mode=mode, key=key,
                  eval_s=time.time() - start)
    os.makedirs(osp.dirname(path), exist_ok=True)
    with open(path, 'w') as f:
        json.dump(result, f, indent=2)
    m = result['metrics']
    print(f"{label}: {result['images']} images, "
          f"{result['forward_passes_per_image']:.2f} passes and "
          f"{result['ms_per_image_median']:.0f} ms per image, AP_vt "
          f"{_points(m, 'dense/AP_vt'):.2f}, AP_t "
          f"{_points(m, 'dense/AP_t'):.2f} ({result['eval_s']:.0f} s)",
          flush=True)
    return result


# ----------------------------------------------------------------------
# the table
# ----------------------------------------------------------------------
def _points(metrics: Dict[str, float], key: str) -> float:
    """A metric in points; -1 (nothing to score) stays -1."""
    value = metrics.get(key, -1.0)
    return 100.0 * value if value >= 0 else value


def _spread(values: Sequence[float]) -> Dict[str, float]:
    # As synthetic_benchmark.summarize: sample std, 0 for one seed.
    return dict(mean=statistics.fmean(values),
                std=statistics.stdev(values) if len(values) > 1 else 0.0,
                min=min(values), max=max(values))


def summarize(results: Sequence[dict], rows: Sequence[str]) -> dict:
    """Per table row (``<row>``, ``<row> + SAHI``): mean / std / min / max
    over seeds of every column, forward passes per image and each run's
    median ms/image."""
    summary = {}
    for row in rows:
        for mode, suffix in MODES:
            mine = [r for r in results if r['row'] == row
                    and r['mode'] == mode]
            if not mine:
                continue
            columns = {c: _spread([_points(r['metrics'], k) for r in mine])
                       for c, k in COLUMNS}
            columns['passes'] = _spread(
                [r['forward_passes_per_image'] for r in mine])
            columns['ms'] = _spread([r['ms_per_image_median'] for r in mine])
            columns['seeds'] = [r['seed'] for r in mine]
            summary[row + suffix] = columns
    return summary


def goal_check(summary: dict) -> List[str]:
    """The issue's goal lines: ZoomDet + SAHI minus uniform + SAHI."""
    zoom, base = GOAL_ROWS
    if zoom not in summary or base not in summary:
        return [f'goal: needs rows {zoom!r} and {base!r}']
    lines = []
    for column, bound in GOALS:
        gain = summary[zoom][column]['mean'] - summary[base][column]['mean']
        lines.append(f'{column} {zoom} - {base}: {gain:+.2f} (goal >= '
                     f'+{bound:.2f}): {"met" if gain >= bound else "NOT met"}')
    passes = [summary[r]['passes']['mean'] for r in GOAL_ROWS]
    lines.append(f'forward passes per image {zoom} / {base}: {passes[0]:.2f}'
                 f' / {passes[1]:.2f} (goal <=): '
                 f'{"met" if passes[0] <= passes[1] else "NOT met"}')
    return lines


def _cell(stats: Dict[str, float], digits: int = 2) -> str:
    return f"{stats['mean']:.{digits}f} ± {stats['std']:.{digits}f}"


def markdown(summary: dict, results: Sequence[dict], goals: Sequence[str],
             settings: dict) -> str:
    names = [c for c, _ in COLUMNS]
    lines = [f"# Sliced inference on the synthetic benchmark "
             f"({settings['split']} split)", '',
             f"Runs of `{settings['benchmark']}`, seeds {settings['seeds']}; "
             f"SAHI: {settings['slice'][0]} x {settings['slice'][1]} slices, "
             f"overlap {settings['overlap']}, full pass "
             f"{'on' if settings['full_pass'] else 'off'}, merge "
             f"{settings['merge']} ({settings['match_metric']} > "
             f"{settings['match_threshold']}); machine: "
             f"{settings['machine']}.", '',
             'Mean ± std over seeds, AP in points. AP .. AP_s: '
             f"DenseCocoMetric (maxDets {max(settings['max_dets'])}, AI-TOD "
             'ranges: vt < 8², t 8²-16², s 16²-32²); AP_coco: CocoMetric '
             '(maxDets 100). ms/image: each run\'s median (decode, slicing, '
             'passes, merge; not the scoring).', '',
             '| row | ' + ' | '.join(names) + ' | passes/image | ms/image |',
             '|---' * (len(names) + 3) + '|']
    for row, columns in summary.items():
        cells = [_cell(columns[c]) for c in names]
        cells += [_cell(columns['passes']), _cell(columns['ms'], 0)]
        lines.append(f'| {row} | ' + ' | '.join(cells) + ' |')
    lines += ['', *[f'- {g}' for g in goals], '', '## Runs', '',
              '| row | seed | ' + ' | '.join(names)
              + ' | passes/image | ms/image |',
              '|---' * (len(names) + 4) + '|']
    for r in results:
        cells = [f"{_points(r['metrics'], k):.2f}" for _, k in COLUMNS]
        cells += [f"{r['forward_passes_per_image']:.2f}",
                  f"{r['ms_per_image_median']:.0f}"]
        lines.append(f"| {r['row']}{dict(MODES)[r['mode']]} | {r['seed']} | "
                     + ' | '.join(cells) + ' |')
    lines += ['', '## Settings', '', '```json',
              json.dumps(settings, indent=2), '```', '']
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    args = parse_args(argv)
    runs = find_runs(args.benchmark, args.rows, args.split)
    found = [set(by_seed) for by_seed in runs.values()]
    # Every row on the same seeds: a row with a seed more would not be
    # compared like for like.
    seeds = sorted(args.seeds if args.seeds is not None
                   else set.intersection(*found))
    missing = [f'{row}_seed{s}' for row in args.rows for s in seeds
               if s not in runs[row]]
    if missing or not seeds:
        found_text = {row: sorted(by_seed) for row, by_seed in runs.items()}
        raise SystemExit(
            f'{args.benchmark}: no finished {args.split} run '
            f'{missing if missing else "common to every row"}; finished '
            f'seeds per row: {found_text}')
    print(f'sliced benchmark: rows {args.rows} x seeds {seeds} of '
          f'{args.benchmark}, {args.split} split', flush=True)
    results = [evaluate(runs[row][seed], mode, args)
               for row in args.rows for seed in seeds for mode, _ in MODES]
    summary = summarize(results, args.rows)
    goals = goal_check(summary)
    settings = dict(
        benchmark=args.benchmark, rows=args.rows, seeds=seeds,
        split=args.split, slice=list(args.slice), overlap=args.overlap,
        full_pass=args.full_pass, merge=args.merge,
        match_metric=args.match_metric,
        match_threshold=args.match_threshold,
        class_agnostic=args.class_agnostic, score_thr=args.score_thr,
        max_dets=args.max_dets, max_images=args.max_images,
        device=args.device, cfg_options=args.cfg_options,
        machine=f'{platform.machine()}, {os.cpu_count()} CPUs, '
        f'device {args.device}',
        command=' '.join([osp.basename(sys.argv[0]), *sys.argv[1:]]))
    out = dict(settings=settings, summary=summary, runs=results, goals=goals)
    os.makedirs(args.out, exist_ok=True)
    with open(osp.join(args.out, 'results.json'), 'w') as f:
        json.dump(out, f, indent=2)
    with open(osp.join(args.out, 'results.md'), 'w') as f:
        f.write(markdown(summary, results, goals, settings))
    for row, columns in summary.items():
        print(f'{row:20s} ' + '  '.join(
            f"{c} {columns[c]['mean']:6.2f}±{columns[c]['std']:<5.2f}"
            for c, _ in COLUMNS)
            + f"  passes {columns['passes']['mean']:.2f}"
            f"  ms {columns['ms']['mean']:.0f}", flush=True)
    for line in goals:
        print(line, flush=True)
    print(f"written to {osp.join(args.out, 'results.md')}, results.json",
          flush=True)
    return out


if __name__ == '__main__':
    main()
