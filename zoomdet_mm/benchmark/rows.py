"""The benchmark's rows (one config each) and its reported columns."""
import os.path as osp
from dataclasses import dataclass, replace
from typing import Dict, Optional, Sequence, Tuple, Union

#: The repository root: the rows' configs live in its ``configs/``.
ROOT = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
CONFIGS = osp.join(ROOT, 'configs', 'synthetic')


@dataclass(frozen=True)
class Row:
    """A row of the comparison.

    Args:
        config: its config file.
        iters: its iterations as a multiple of ``--iters``, or
            ``'matched'``: ``--iters`` times the measured train-step time
            ratio of ZoomDet over ``matched_from``.
        canvas: its canvas as a multiple of ``--canvas``.
        weights_of: a row whose training this one shares (its config
            trains exactly as that row's): it is only tested, with that
            row's final checkpoint of the same seed.
        matched_from: with ``iters='matched'``: the row whose train step
            is timed against ZoomDet's (this row's config trains as it).
    """
    config: str
    iters: Union[float, str] = 1.0
    canvas: float = 1.0
    weights_of: Optional[str] = None
    matched_from: str = 'uniform'


#: The benchmark's detectors (``--detector``), each a slim proxy of its
#: own configs (``<detector>_r18-slim_<method>_synthetic-drone.py``).
DETECTORS = ('fcos', 'faster-rcnn', 'retinanet')


def synthetic_config(name: str, detector: str = 'fcos') -> str:
    """The path of ``detector``'s synthetic config of method ``name``."""
    return osp.join(CONFIGS,
                    f'{detector}_r18-slim_{name}_synthetic-drone.py')


def detector_row(row: Row, detector: str) -> Row:
    """``row`` (an FCOS row of :data:`METHODS`) with ``detector``'s config
    of the same method."""
    if detector not in DETECTORS:
        raise ValueError(f'unknown detector {detector!r}: choose from '
                         f'{list(DETECTORS)}')
    prefix = osp.join(CONFIGS, 'fcos_r18-slim_')
    if detector == 'fcos' or not row.config.startswith(prefix):
        return row
    return replace(row, config=synthetic_config(
        row.config[len(prefix):-len('_synthetic-drone.py')], detector))


#: The rows, in table order.
METHODS: Dict[str, Row] = {
    'uniform': Row(synthetic_config('uniform_512x384')),
    'uniform-matched': Row(synthetic_config('uniform_512x384'),
                           iters='matched'),
    'zoomdet': Row(synthetic_config('zoomdet_512x384')),
    'zoomdet-paper': Row(synthetic_config('zoomdet-paper_512x384')),
    'random-warp': Row(synthetic_config('random-warp_512x384')),
    'uniform-hires': Row(synthetic_config('uniform_1024x768'), canvas=2.0),
    'saliency': Row(synthetic_config('saliency_512x384')),
    'fovea-lkde': Row(synthetic_config('fovea-lkde_512x384')),
    'fovea-kde': Row(synthetic_config('fovea-kde_512x384')),
    'lzu': Row(synthetic_config('lzu_512x384')),
    'fovea-original': Row(synthetic_config('fovea-original_512x384')),
    'zoomdet-rb': Row(synthetic_config('zoomdet-rb_512x384')),
    'fovea-two-pass': Row(synthetic_config('fovea-two-pass_512x384'),
                          weights_of='fovea-lkde'),
    'saliency-matched': Row(synthetic_config('saliency_512x384'),
                            iters='matched', matched_from='saliency'),
}
#: The paper's comparison samplers, as zoom generators.
GENERATOR_METHODS = ('saliency', 'fovea-lkde', 'fovea-kde', 'lzu',
                     'fovea-original', 'fovea-two-pass', 'saliency-matched')
#: What ``make benchmark`` runs (``uniform-hires`` costs about as much as
#: the other rows together: ``--methods uniform-hires`` adds it).
DEFAULT_METHODS = ('uniform', 'uniform-matched', 'zoomdet', 'random-warp')
#: The row every other row's train step is timed against.
MATCHED_TO = 'zoomdet'
#: Reported columns: (name, key in the Runner's metrics, scale).
COLUMNS: Tuple[Tuple[str, str, float], ...] = (
    ('AP', 'coco/bbox_mAP', 100.0), ('AP50', 'coco/bbox_mAP_50', 100.0),
    ('AP75', 'coco/bbox_mAP_75', 100.0), ('AP_s', 'coco/bbox_mAP_s', 100.0),
    ('AP_m', 'coco/bbox_mAP_m', 100.0), ('AP_vt', 'dense/AP_vt', 100.0),
    ('AP_t', 'dense/AP_t', 100.0), ('ZR_s', 'zoom/ZR_s', 1.0),
    ('ZR_m', 'zoom/ZR_m', 1.0), ('ZRbox_s', 'zoom/ZRbox_s', 1.0))


def metric_value(run: dict, key: str, scale: float) -> float:
    """A run's metric ``key`` times ``scale``; ``-1`` (COCO's "no such
    boxes") stays ``-1``, as does a metric the run lacks."""
    value = run['metrics'].get(key, -1.0)
    return value * scale if value >= 0 else value


def resolve_rows(methods: Sequence[str], extra: Sequence[str] = (),
                 detector: str = 'fcos') -> Dict[str, Row]:
    """:data:`METHODS` with ``detector``'s configs, plus the
    ``NAME=CONFIG`` rows of ``extra``.

    Raises:
        ValueError: an unknown detector, an extra row that is not
            ``NAME=CONFIG`` with an existing file, a name of ``methods``
            that is no row, or one that ``detector`` has no config of.
    """
    rows = {name: detector_row(row, detector)
            for name, row in METHODS.items()}
    for item in extra:
        name, sep, config = item.partition('=')
        if not sep or not osp.isfile(config):
            raise ValueError(f'--method needs NAME=CONFIG with an existing '
                             f'config file, got {item!r}')
        rows[name] = Row(config)
    unknown = [m for m in methods if m not in rows]
    if unknown:
        raise ValueError(f'unknown --methods {unknown}: choose from '
                         f'{list(rows)} or add one with --method '
                         'NAME=CONFIG')
    missing = [m for m in methods if not osp.isfile(rows[m].config)]
    if missing:
        have = [m for m, row in rows.items() if osp.isfile(row.config)]
        raise ValueError(f'--detector {detector} has no config of '
                         f'{missing} ({rows[missing[0]].config}): its rows '
                         f'are {have}')
    return rows


def timed_base(methods: Dict[str, Row], method: str) -> str:
    """The row whose train step stands for ``method``'s: itself, the row
    it is matched from, or the row whose weights it tests."""
    row = methods[method]
    if row.weights_of is not None:
        return timed_base(methods, row.weights_of)
    return row.matched_from if row.iters == 'matched' else method
