"""The synthetic drone benchmark: uniform vs ZoomDet, through mmdet's Runner.

Every row (a config) is trained from scratch with the same seed, canvas,
batch and data order, starting from the same initial detector (the zoom
modules draw from a random stream of their own), and is scored once, at the
end, by ``CocoMetric`` and ``ZoomRatioMetric`` on the held-out **test**
split. Choices are made on val (``--split val``); the test split is for
reporting only.

Rows (:data:`METHODS`):

- ``uniform``: mmdet's plain ``Resize`` of each frame to the canvas;
- ``uniform-matched``: the same, given as many more iterations as a ZoomDet
  training step measurably costs more: before training, the two configs'
  train steps (data loading included) are timed on real batches in
  alternating order (A B B A ...), and the ratio of the medians scales the
  iterations (``compute_match.json``);
- ``zoomdet``: the learned zoom, the same canvas sampled from the full frame;
- ``random-warp``: the control of the learned zoom: random smooth warps in
  training (boxes moved by the same transform), the identity at test. What
  ZoomDet adds beyond it is the magnification's, not the augmentation's;
- ``uniform-hires`` (not run by default: 4x the pixels): the uniform
  detector on a 2x canvas, the reference of what the zoom should recover;
- the paper's comparison samplers (not run by default:
  ``--methods`` :data:`GENERATOR_METHODS`), each ZoomDet's config with
  another zoom generator: ``saliency`` (Recasens et al.: a learned
  saliency and the Gaussian attraction), ``fovea-lkde`` / ``fovea-kde``
  (FOVEA: the KDE saliency of the jittered GT in training, of the
  training set's boxes at test, learned or fixed bandwidth and
  amplitude), ``lzu`` (LZU: the Saliency zoom, the backbone's features
  unzoomed, boxes in the uniform space), ``fovea-original`` (FOVEA's LKDE
  trained as its authors do, in the original space: ``FoveaFCOSHead``).
  The KDE prior of the training boxes (``kde_prior_train.json``) is
  written under ``--out`` first;
- ``fovea-two-pass`` (not run by default): ``fovea-lkde``'s checkpoints
  tested in FOVEA's two-pass mode (``TwoPassZoomDetector``: the first
  pass's detections make the second pass's KDE), no training of its own;
- ``saliency-matched`` (not run by default): the ``saliency`` row with
  its iterations scaled by the measured ZoomDet / Saliency train-step
  ratio (``compute_match_saliency.json``), the comparison at equal compute;
- ``zoomdet-rb`` (not run by default): ZoomDet-rb, the zoom read off the
  backbone's own stride-8 level by one convolution and applied to the
  features of the uniform canvas (``FeatureZoomBackbone``).

Every other row that trains a config of its own has its train step timed
against ZoomDet's the same way (``compute_match_<row>.json``); the table's
*train compute* is a row's iterations times its step, as a multiple of
ZoomDet's. (Each run's own median step, *in-run s/iter*, does not compare
rows: runs made at different times meet the machine at different speeds.)

After training, every row's cost is measured on its final checkpoint, in
one run, in alternating order (``cost.json``): FLOPs, and inference
milliseconds per test image end to end as a user meets them (JPEG decode,
pipeline, model, and for ZoomDet the zoom and the unwarp).

The benchmark is resumable: each (row, seed) run writes ``result.json``
into its work dir, and a later call with the same settings reuses it, so
seeds or rows can be added one call at a time. Writes, under ``--out``:
``results.json`` (every setting, run, cost and mean / std / min / max per
row), ``results.md``, ``pictures/*.png`` (``--pictures N``: per test frame,
the GT and every row's predictions on the densest cluster, and every
zooming row's canvas with the warped GT and its magnification map), and the
runs' mmengine work dirs (log, config dump, final checkpoint).

Examples::

    python tools/synthetic_benchmark.py                      # make benchmark
    python tools/synthetic_benchmark.py --seeds 0 1 2 3      # one more seed
    python tools/synthetic_benchmark.py --methods uniform-hires
    python tools/synthetic_benchmark.py --split val --seeds 0 \\
        --methods zoomdet --out outputs/ablation/smooth \\
        --cfg-options model.data_preprocessor.offset_net.smoothing=1.0
    python tools/demo.py    # one seed, two rows, pictures (make demo)
"""
import argparse
from typing import Optional, Sequence

from zoomdet_mm.benchmark import add_benchmark_arguments, run_command_line


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    add_benchmark_arguments(parser)
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None,
         title: str = 'synthetic drone benchmark') -> dict:
    """Run the benchmark with the command line's options (``argv``:
    ``sys.argv[1:]`` when ``None``); ``results.json``'s content."""
    return run_command_line(parse_args(argv), title)


if __name__ == '__main__':
    main()
