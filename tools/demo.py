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
a few test frames (GT, both models' predictions, the zoomed canvas with the
warped GT and the magnification map with its scale).

One seed of the benchmark's protocol and a short schedule: the numbers
show the mechanism working, not a converged comparison; the multi-seed
comparison with the compute-matched and random-warp rows is
``make benchmark`` (``tools/synthetic_benchmark.py``), whose options this
script shares (``python tools/demo.py --help``).
"""
import sys
from typing import Optional, Sequence

# the sibling script (this script's folder is first on sys.path)
from synthetic_benchmark import main as benchmark

DEMO_DEFAULTS = ['--out', 'outputs/demo', '--seeds', '0', '--iters', '600',
                 '--methods', 'uniform', 'zoomdet',
                 '--pictures', '3', '--timing-images', '8',
                 # the benchmark's 40 would add half a minute
                 '--timing-steps', '16',
                 '--log-interval', '50']


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """The benchmark with the demo's defaults; later arguments win."""
    argv = sys.argv[1:] if argv is None else list(argv)
    return benchmark([*DEMO_DEFAULTS, *argv], title='ZoomDet demo')


if __name__ == '__main__':
    main()
