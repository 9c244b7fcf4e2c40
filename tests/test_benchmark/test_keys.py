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
#: Keys of the old script (see the module docstring), run by run: every
#: row at seed 0 and 600 iterations, except FOVEA's, whose config names its
#: prior by absolute path (machine-dependent; the prior's file name is
#: pinned below).
OLD_KEYS = {
    'uniform': '15b7d562cf64b413584dbe26f289eed605e00635',
    'uniform-matched': '7490724b3d299875c19884eb0f4c04087247d0c6',
    'zoomdet': '2689962c8e0b2f102c22fc88d2029ae7a8256cf3',
    'random-warp': '0321f83f14ec0b19a7c69f139d8e73b2b437df01',
    'uniform-hires': 'b05fda7afe234794355e42ad26381e77ee49c00d',
    'saliency': 'b15a275bff4ce72160ac26728a26e8e74ece9eb4',
    'lzu': '44563744e0c2ae46b696dcf7787d502c07bf79a2',
    'zoomdet-rb': 'ea3e8d8328600e546af8663fe15d05630dc67060',
    'saliency-matched': '66f8ce4a53623e7ee5e9de4c022c9089344ef951',
    # a row added after 4d4ad9e (2026-12-22), pinned as it came
    'zoomdet-paper': '79c6626126333c31d26c3f451352dcc8c3d38969',
    'zoomdet_seed1_750': '2bbd427266c5d20fc006b487c03ce04d575f449f',
    'zoomdet_val_options': 'c290d7025b5fc38559608653563dda0a3598c08e',
    'train_ratio': 'aeb372601f3a55b53b312c38273c433ac60405ba',
    'train_ratio_saliency': '3e055a2e7cead44ad5944d61bfe5e1a97ebdb071',
    'cost': 'cd3259221b2a4c9b816d467806eaea43717b88d4-48-no-annotations',
}
#: The rows whose run keys are pinned.
PINNED_ROWS = [m for m in METHODS if not m.startswith('fovea')]


def _key(method: str, seed: int = 0, iters: int = 600,
         options: Optional[BenchmarkOptions] = None) -> str:
    cfg = row_config(options or BenchmarkOptions(), METHODS[method], method,
                     seed, iters)
    return run_key(cfg, DATA)


def test_every_row_but_fovea_is_pinned():
    assert set(PINNED_ROWS) <= set(OLD_KEYS)
    assert len(PINNED_ROWS) == len(METHODS) - 4


@pytest.mark.parametrize('method', PINNED_ROWS)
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
    # another timed row: its key still says 'uniform' inside
    saliency = row_config(options, METHODS['saliency'], 'saliency', 0, 600)
    assert train_ratio_key(saliency, pair['zoomdet'], DATA,
                           40) == OLD_KEYS['train_ratio_saliency']
    assert cost_key([('uniform', OLD_KEYS['uniform']),
                     ('zoomdet', OLD_KEYS['zoomdet'])],
                    48) == OLD_KEYS['cost']
    # a test-only row: its own key, then the trained row's
    assert borrowed_weights_key('a', 'b') == 'a-b'
    assert compute_match_file('uniform') == 'compute_match.json'
    assert compute_match_file('saliency') == 'compute_match_saliency.json'
    assert kde_prior_file('out', 64.0, 1.0, (31, 51)) == (
        'out/kde_prior_train_bw64_a1_31x51.json')
