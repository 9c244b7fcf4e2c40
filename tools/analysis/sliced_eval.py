"""Sliced inference (SAHI) over a COCO-format set, scored and timed.

Any mmdet config + checkpoint, uniform or ZoomDet (the box-warp hook is
attached by ``zoomdet_mm.apis.sahi.ZoomDetSahiModel``). Each image is cut
into ``--slice W H`` windows overlapping by ``--overlap``, every window goes
through the config's test pipeline and the detector, the boxes are shifted
to the image, a full-image pass is added (``--full-pass``, the default),
and everything is merged by ``--merge`` (NMS or NMM). ``--no-slice`` runs
one full-image pass and no merge through the same model wrapper, which
gives the rows without SAHI.

Scored by ``DenseCocoMetric`` (``dense/``: AP at ``--max-dets``' largest
budget, AI-TOD's area ranges, AR at each budget) and mmdet's ``CocoMetric``
(``coco/``, maxDets 100). Each image keeps its ``max(--max-dets)``
best-scored merged boxes. Writes a JSON with the metrics, the forward
passes per image and the milliseconds per image (decode, slicing, every
forward pass, shifting and merging; not the scoring).

Example (the synthetic test split, 768 x 576 slices, 20 % overlap)::

    python tools/analysis/sliced_eval.py \\
        configs/synthetic/fcos_r18-slim_zoomdet_512x384_synthetic-drone.py \\
        work_dirs/zoomdet/iter_600.pth \\
        --ann data/synthetic_drone/annotations/test.json \\
        --img-dir data/synthetic_drone/test --slice 768 576 --overlap 0.2 \\
        --out outputs/sliced/zoomdet_sahi.json
"""
import json
import os
import os.path as osp
from typing import Dict, Optional, Sequence

from zoomdet_mm.apis.sliced_eval import parse_args, run


def main(argv: Optional[Sequence[str]] = None) -> Dict[str, object]:
    args = parse_args(argv, description=__doc__.split('\n\n')[0])
    result = run(args)
    os.makedirs(osp.dirname(osp.abspath(args.out)), exist_ok=True)
    with open(args.out, 'w') as f:
        json.dump(result, f, indent=2)
    m = result['metrics']
    print(f"{result['images']} images, "
          f"{result['forward_passes_per_image']:.2f} forward passes and "
          f"{result['ms_per_image']:.0f} ms per image")
    for key in ('dense/AP', 'dense/AP50', 'dense/AP75', 'dense/AP_vt',
                'dense/AP_t', 'dense/AP_s', 'dense/AP_m', 'coco/bbox_mAP'):
        if key in m:
            print(f'{key:16s} {m[key]:.4f}')
    print(f'written to {args.out}')
    return result


if __name__ == '__main__':
    main()
