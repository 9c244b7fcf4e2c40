"""The synthetic drone benchmark's protocol, as library code.

- :mod:`.rows`: the rows (a config each), the reported columns;
- :mod:`.configs`: a row's config as the benchmark runs it;
- :mod:`.keys`: the keys and file names of its caches;
- :mod:`.compute`: the train-step ratios and the matched rows' iterations,
  the train compute, FLOPs and latency;
- :mod:`.runs`: training, testing and resuming a run, ``results.json``;
- :mod:`.tables`: the summary, the goals and the tables;
- :mod:`.pictures`: what the zoom changed, frame by frame;
- :mod:`.options`: what a call runs, and its command-line options;
- :mod:`.protocol`: all of it, end to end (:func:`run_benchmark`).

``tools/synthetic_benchmark.py``, ``tools/demo.py`` and
``tools/benchmark_tables.py`` are command lines over it.
"""
from .compute import (build_model, measure_cost, measure_train_ratio,
                      row_iters, train_compute, train_step)
from .configs import (load_config, set_canvas, set_kde_prior, set_schedule,
                      set_split, split_dataset, split_of)
from .keys import (PROTOCOL_VERSION, borrowed_weights_key, compute_match_file,
                   cost_key, kde_prior_file, run_key, train_ratio_key)
from .options import (BenchmarkOptions, add_benchmark_arguments,
                      options_from_args)
from .protocol import row_config, run_benchmark, run_command_line
from .rows import (COLUMNS, DEFAULT_METHODS, DETECTORS, GENERATOR_METHODS,
                   MATCHED_TO, METHODS, Row, detector_row, metric_value,
                   resolve_rows, synthetic_config, timed_base)
from .runs import (Clock, cached, read_results, run_borrowed, run_one,
                   write_results)
from .tables import (BEGIN_MARKER, END_MARKER, GOALS, console_table,
                     goal_check, markdown, render_tables,
                     replace_marked_block, summarize)

__all__ = [
    'build_model', 'measure_cost', 'measure_train_ratio', 'row_iters',
    'train_compute', 'train_step', 'load_config', 'set_canvas',
    'set_kde_prior', 'set_schedule', 'set_split', 'split_dataset',
    'split_of', 'PROTOCOL_VERSION', 'borrowed_weights_key',
    'compute_match_file', 'cost_key', 'kde_prior_file', 'run_key',
    'train_ratio_key', 'BenchmarkOptions', 'add_benchmark_arguments',
    'options_from_args', 'row_config', 'run_benchmark', 'run_command_line',
    'COLUMNS', 'DEFAULT_METHODS', 'DETECTORS', 'GENERATOR_METHODS',
    'MATCHED_TO', 'METHODS', 'Row', 'detector_row', 'metric_value',
    'resolve_rows', 'synthetic_config', 'timed_base',
    'Clock', 'cached', 'read_results', 'run_borrowed', 'run_one',
    'write_results', 'BEGIN_MARKER', 'END_MARKER', 'GOALS', 'console_table',
    'goal_check', 'markdown', 'render_tables', 'replace_marked_block',
    'summarize'
]
