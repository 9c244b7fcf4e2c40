"""The cache keys of the benchmark stay what the script gave before its
protocol moved into the package, so that runs cached under outputs/ by the
old script are found by the new one.

The expected values were computed by ``tools/synthetic_benchmark.py`` at
commit 4d4ad9e (its ``run_key`` and ``main``'s inline keys) on the same
row configs and the same fake data description. They also pin the configs'
resolved values: a change to ``configs/synthetic/`` that changes what a row
trains must change its key (and retrain it), so update these values only
for such a change, and say so in its commit.
"""
from typing import Optional

import pytest

from zoomdet_mm.benchmark import (METHODS, BenchmarkOptions,
                                  borrowed_weights_key, compute_match_file,
                                  cost_key, kde_prior_file, row_config,
                                  run_key, train_ratio_key)

#: What ``make_synthetic_drone`` describes, faked (the key hashes it as is).
DATA = dict(folder='/data/synthetic_drone', seed=0,
            counts={'train': {'frames': 4}, 'test': {'frames': 2}},
            generator_version=3)
#: Keys of the old script (see the module docstring).
OLD_KEYS = {
    'uniform': 'TODO',
    'zoomdet': 'TODO',
    'random-warp': 'TODO',
    'uniform-hires': 'TODO',
    'zoomdet_seed1_750': 'TODO',
    'zoomdet_val_options': 'TODO',
    'train_ratio': 'TODO',
    'cost': 'TODO',
}


def _key(method: str, seed: int = 0, iters: int = 600,
         options: Optional[BenchmarkOptions] = None) -> str:
    cfg = row_config(options or BenchmarkOptions(), METHODS[method], method,
                     seed, iters)
    return run_key(cfg, DATA)


@pytest.mark.parametrize('method',
                         ['uniform', 'zoomdet', 'random-warp',
                          'uniform-hires'])
def test_run_keys_of_the_default_settings_are_the_old_scripts(method):
    assert _key(method) == OLD_KEYS[method]


def test_run_keys_see_seed_iterations_split_and_options():
    assert _key('zoomdet', seed=1, iters=750) == OLD_KEYS[
        'zoomdet_seed1_750']
    options = BenchmarkOptions(
        split='val', cfg_options={'model.test_cfg.score_thr': 0.0})
    assert _key('zoomdet', options=options) == OLD_KEYS[
        'zoomdet_val_options']


def test_timing_keys_and_file_names_are_the_old_scripts():
    options = BenchmarkOptions()
    pair = {m: row_config(options, METHODS[m], m, 0, 600)
            for m in ('uniform', 'zoomdet')}
    assert train_ratio_key(pair['uniform'], pair['zoomdet'], DATA,
                           40) == OLD_KEYS['train_ratio']
    assert cost_key([('uniform', OLD_KEYS['uniform']),
                     ('zoomdet', OLD_KEYS['zoomdet'])],
                    48) == OLD_KEYS['cost']
    # a test-only row: its own key, then the trained row's
    assert borrowed_weights_key('a', 'b') == 'a-b'
    assert compute_match_file('uniform') == 'compute_match.json'
    assert compute_match_file('saliency') == 'compute_match_saliency.json'
    assert kde_prior_file('out', 64.0, 1.0, (31, 51)) == (
        'out/kde_prior_train_bw64_a1_31x51.json')
