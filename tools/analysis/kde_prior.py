"""The dataset-wide KDE saliency prior of FOVEA (KDE-SD) from COCO boxes.

For each image of a COCO-format annotation file, the KDE saliency of its
boxes (``zoomdet_mm.structures.box_kde``: ``1 + a sum_b g_b``, one Gaussian
per box at its centre, per-axis variance ``bandwidth x box side``, in that
image's source pixels, see ``--resize``) is computed on the ``m x n``
lattice spanning the image (node ``(r, c)`` at the fraction ``(c / (n -
1), r / (m - 1))``), and the maps are averaged over the images (an image
without boxes adds the uniform floor).
``KDEGenerator(test_saliency='prior', prior=OUT_JSON)`` zooms every test
image by it.

Boxes used: those of known images with ``iscrowd`` 0, no ``ignore`` flag,
width and height >= 1 px and some area inside the image (mmdet's
``CocoDataset`` rules); the others are counted by reason and printed.

The bandwidth is in the pixels the ``KDEGenerator`` sees, its source (the
training pipeline's output), and a Gaussian's width grows with the square
root of a box's side, not with the side: give the pipeline's resize with
``--resize W H`` (mmdet's ``Resize(scale=(W, H), keep_ratio=True)``), so
that each image and its boxes are rescaled first, as in training; without
it, original-image pixels.

Writes ``OUT_JSON``: ``lattice [m, n]``, ``saliency`` (m rows of n),
``bandwidth``, ``amplitude``, ``resize``, ``images``, ``boxes``,
``skipped`` and ``source`` (the annotation file). Use the bandwidth,
amplitude and lattice of the ``KDEGenerator`` it is for.

Example::

    ANN=data/VisDrone2019-DET/annotations
    python tools/analysis/kde_prior.py \\
        $ANN/train.json $ANN/kde_prior_train.json \\
        --bandwidth 64 --amplitude 1 --lattice 31 51 --resize 1333 800 \\
        --picture outputs/kde_prior.png
"""
import argparse
from typing import Optional, Sequence

from zoomdet_mm.apis.kde_prior import write_kde_prior


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    parser.add_argument('ann_json', help='COCO-format annotation file '
                        '(the training split)')
    parser.add_argument('out_json', help='the prior file to write')
    parser.add_argument('--bandwidth', type=float, default=64.0,
                        help='source pixels: variance = bandwidth x box '
                        'side (KDEGenerator bandwidth)')
    parser.add_argument('--amplitude', type=float, default=1.0,
                        help='weight of the boxes against the floor 1')
    parser.add_argument('--lattice', type=int, nargs=2, default=(31, 51),
                        metavar=('ROWS', 'COLS'),
                        help='the KDEGenerator lattice')
    parser.add_argument('--resize', type=int, nargs=2, metavar=('W', 'H'),
                        help="the training pipeline's Resize scale "
                        '(keep_ratio): boxes in its pixels (default: '
                        'original pixels)')
    parser.add_argument('--picture', help='also write a PNG heat map')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    args = parse_args(argv)
    return write_kde_prior(args.ann_json, args.out_json,
                           bandwidth=args.bandwidth, amplitude=args.amplitude,
                           lattice=tuple(args.lattice), resize=args.resize,
                           picture=args.picture)


if __name__ == '__main__':
    main()
