"""The main job (``make demo``): uniform vs ZoomDet on synthetic drone data.

Generates the synthetic drone dataset when it is not there yet (cached in
``data/synthetic_drone``, under a minute), then trains an FCOS detector
from scratch twice through mmdet's Runner, the same way except for the zoom:
once on the plain 512 x 384 resize of each 1536 x 1152 frame (uniform) and
once on a 512 x 384 canvas sampled by ZoomDet's learned zoom (same seed,
initial detector, data order, iterations and canvas). Both are scored on
the held-out test split with CocoMetric and ZoomRatioMetric, and timed end
to end on a few test images; a side-by-side table is printed, and
``outputs/demo/`` receives ``results.json``, ``results.md`` and pictures of
a few test frames: on the crop where the two rows differ most, which GT
boxes each row found (green) and missed (red), then the zoomed canvas with
the warped GT and the magnification map with its scale.

One seed of the benchmark's protocol and a short schedule: the numbers
show the mechanism working, not a converged comparison; the multi-seed
comparison with the compute-matched and random-warp rows is
``make benchmark`` (``tools/synthetic_benchmark.py``), whose options this
script shares (``python tools/demo.py --help``). The protocol is
:mod:`zoomdet_mm.benchmark`.
"""
import argparse
from typing import Optional, Sequence

from zoomdet_mm.benchmark import (BenchmarkOptions, add_benchmark_arguments,
                                  run_command_line)

#: The benchmark's protocol at one seed and two rows; the command line's
#: options override these.
DEMO_OPTIONS = BenchmarkOptions(
    out='outputs/demo', seeds=(0, ), iters=600,
    methods=('uniform', 'zoomdet'), pictures=3, timing_images=8,
    # the benchmark's 40 would add half a minute
    timing_steps=16, log_interval=50)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    add_benchmark_arguments(parser, DEMO_OPTIONS)
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """The benchmark with the demo's defaults (``argv``: ``sys.argv[1:]``
    when ``None``); ``results.json``'s content."""
    return run_command_line(parse_args(argv), 'ZoomDet demo')


if __name__ == '__main__':
    main()
