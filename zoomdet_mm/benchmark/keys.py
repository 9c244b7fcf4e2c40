"""The keys and file names of the benchmark's caches.

Every cached file of the benchmark (a run's ``result.json``, the timings
``compute_match*.json`` and ``cost.json``) stores the key it was made with
and is reused only while the key is the same. The keys are sha1 hashes of
the resolved config's ``pretty_text`` (its values, not the file's
comments), the data's description and :data:`PROTOCOL_VERSION`. Changing
how any of them is written would retrain every cached run, so
``tests/test_benchmark/test_keys.py`` pins them to the values the script
gave before the protocol moved into this package.
"""
import copy
import hashlib
import json
import os.path as osp
from typing import Sequence, Tuple

from mmengine.config import Config

#: Bumped when a run's protocol changes: older result.json files are
#: then trained again instead of reused.
PROTOCOL_VERSION = 2

#: Config keys that no benchmark run reads (mmdet's ``test.py --tta``
#: alone does): left out of the keys, so that adding them retrains nothing.
NOT_READ_BY_RUNS = ('tta_model', 'tta_pipeline', 'zoom_tta_pipeline')


def run_key(cfg: Config, data: dict) -> str:
    """What a run's result depends on: its whole config and the data.

    Args:
        cfg: the row's config as the benchmark runs it
            (:func:`~zoomdet_mm.benchmark.configs.load_config`).
        data: the data's description (folder, seed, counts, generator
            version).

    Returns:
        A 40-digit sha1 hex digest.
    """
    read = copy.deepcopy(cfg)
    for name in NOT_READ_BY_RUNS:
        read.pop(name, None)
    text = json.dumps(dict(protocol=PROTOCOL_VERSION, config=read.pretty_text,
                           data=data), sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()


def borrowed_weights_key(key: str, trained_key: str) -> str:
    """The key of a row that only tests (``Row.weights_of``): its own run
    key and that of the run whose checkpoint it tests."""
    return f'{key}-{trained_key}'


def train_ratio_key(base_cfg: Config, matched_cfg: Config, data: dict,
                    steps: int) -> str:
    """The key of a timed train-step ratio (``compute_match*.json``).

    Args:
        base_cfg: the config of the row timed against ``matched_cfg``.
        matched_cfg: ZoomDet's config (``MATCHED_TO``).
        data: the data's description, as for :func:`run_key`.
        steps: the train steps timed per config.
    """
    # 'uniform' names the base row whatever it is: the key of the first
    # timed pair, kept so that its stored timing stays valid
    return run_key(matched_cfg, dict(uniform=run_key(base_cfg, data),
                                     steps=steps))


def cost_key(run_keys: Sequence[Tuple[str, str]], images: int) -> str:
    """The key of the inference cost (``cost.json``): each ``(row, run
    key)`` measured, in order, and the test images timed per row."""
    return hashlib.sha1(json.dumps([[m, k] for m, k in run_keys]).encode()
                        ).hexdigest() + f'-{images}-no-annotations'


def compute_match_file(base: str) -> str:
    """The file name of ZoomDet's train-step ratio over row ``base``."""
    return ('compute_match.json' if base == 'uniform' else
            f'compute_match_{base}.json')


def kde_prior_file(out_dir: str, bandwidth: float, amplitude: float,
                   lattice: Tuple[int, int]) -> str:
    """The path of the KDE prior of the training boxes under ``out_dir``
    for a ``KDEGenerator``'s bandwidth, amplitude and ``(m, n)``
    lattice."""
    return osp.join(out_dir, f'kde_prior_train_bw{bandwidth:g}_a'
                    f'{amplitude:g}_{lattice[0]}x{lattice[1]}.json')
