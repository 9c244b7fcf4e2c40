"""What a benchmark call runs, and the command-line options that say it
(shared by ``tools/synthetic_benchmark.py`` and ``tools/demo.py``)."""
import argparse
from dataclasses import asdict, dataclass, field
from typing import Optional, Sequence

from mmengine.config import DictAction

from ..datasets import SyntheticDroneSpec
from .rows import DEFAULT_METHODS, DETECTORS, METHODS

_SPEC = SyntheticDroneSpec()


@dataclass
class BenchmarkOptions:
    """What a benchmark call runs; the fields are the command line's
    options (``--frame-size`` is ``frame_size``, and so on).

    Sizes are ``(w, h)`` pixels; ``iters`` is a row's iterations at
    factor 1; ``method`` holds the extra ``NAME=CONFIG`` rows;
    ``cfg_options`` are ``--cfg-options`` overrides of every row's config.
    """
    out: str = 'outputs/benchmark'
    data: str = 'data/synthetic_drone'
    data_seed: int = 0
    num_train: int = _SPEC.num_train
    num_val: int = _SPEC.num_val
    num_test: int = _SPEC.num_test
    frame_size: Sequence[int] = (_SPEC.width, _SPEC.height)
    canvas: Sequence[int] = (512, 384)
    split: str = 'test'
    seeds: Sequence[int] = (0, 1, 2)
    iters: int = 600
    detector: str = 'fcos'
    methods: Sequence[str] = DEFAULT_METHODS
    method: Sequence[str] = ()
    timing_steps: int = 40
    timing_images: int = 48
    retime: bool = False
    pictures: int = 3
    picture_split: Optional[str] = None
    log_interval: int = 50
    cfg_options: dict = field(default_factory=dict)


def add_benchmark_arguments(parser: argparse.ArgumentParser,
                            defaults: Optional[BenchmarkOptions] = None
                            ) -> None:
    """Add every :class:`BenchmarkOptions` field to ``parser`` as an
    option, its default taken from ``defaults`` (the dataclass's
    defaults when ``None``)."""
    d = defaults or BenchmarkOptions()
    add = parser.add_argument
    add('--out', default=d.out)
    add('--data', default=d.data,
        help='dataset folder (generated when missing)')
    add('--data-seed', type=int, default=d.data_seed)
    add('--num-train', type=int, default=d.num_train)
    add('--num-val', type=int, default=d.num_val)
    add('--num-test', type=int, default=d.num_test)
    add('--frame-size', type=int, nargs=2, default=tuple(d.frame_size),
        metavar=('W', 'H'))
    add('--canvas', type=int, nargs=2, default=tuple(d.canvas),
        metavar=('W', 'H'), help='the detector input')
    add('--split', choices=('test', 'val'), default=d.split,
        help='the split scored: test reports, val chooses')
    add('--seeds', type=int, nargs='+', default=list(d.seeds))
    add('--iters', type=int, default=d.iters,
        help='iterations of a row with factor 1')
    add('--detector', choices=DETECTORS, default=d.detector,
        help="every row's detector: the slim FCOS, Faster R-CNN or "
        'RetinaNet proxy (configs/synthetic/<detector>_r18-slim_*)')
    add('--methods', nargs='+', default=list(d.methods),
        help=f'rows to run, of {list(METHODS)} and --method')
    add('--method', action='append', default=list(d.method),
        metavar='NAME=CONFIG', help='an extra row')
    add('--timing-steps', type=int, default=d.timing_steps,
        help='timed train steps per config for uniform-matched '
        '(alternating)')
    add('--timing-images', type=int, default=d.timing_images,
        help='test images timed per row for ms/image')
    add('--retime', action='store_true', default=d.retime,
        help='time again instead of reusing the stored timings '
        '(compute_match*.json, cost.json), whose keys see the configs and '
        'the data but not the code: after a change that makes a row '
        'faster')
    add('--pictures', type=int, default=d.pictures,
        help='frames to draw (0: none)')
    add('--picture-split', choices=('test', 'val'), default=d.picture_split,
        help='the split whose frames are drawn (default: the scored one)')
    add('--log-interval', type=int, default=d.log_interval)
    add('--cfg-options', nargs='+', action=DictAction,
        default=dict(d.cfg_options), help='key=value overrides of every '
        "row's config, as in mmdet's tools/train.py")


def options_from_args(args: argparse.Namespace) -> BenchmarkOptions:
    """The :class:`BenchmarkOptions` of parsed arguments (those that are
    no field are ignored)."""
    names = asdict(BenchmarkOptions()).keys()
    return BenchmarkOptions(**{k: v for k, v in vars(args).items()
                               if k in names})
