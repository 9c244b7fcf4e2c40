"""What the analysis tools that inspect a ZoomDet model share: loading it
with the box-warp hook, checking the test pipeline keeps GT boxes in
original-image pixels, and the names of the size buckets."""
from typing import Optional, Sequence, Union

import torch.nn as nn
from mmdet.apis import init_detector
from mmdet.structures.bbox import BaseBoxes
from torch import Tensor

from ..engine import attach
from ..models import ZoomDetDataPreprocessor

#: display names of the ZoomRatioMetric's size buckets
BUCKET_NAMES = {'s': 'small', 'm': 'medium', 'l': 'large'}


def check_test_pipeline(pipeline: Sequence[dict]) -> None:
    """Raise unless annotations are loaded after every resize (GT boxes in
    original-image pixels, as in mmdet's test pipelines)."""
    types = [str(t['type']).split('.')[-1] for t in pipeline]  # unscoped
    if 'LoadAnnotations' not in types:
        raise ValueError('the test pipeline loads no annotations')
    load = types.index('LoadAnnotations')
    if any('Resize' in t for t in types[load:]):
        raise ValueError('the test pipeline resizes after LoadAnnotations; '
                         'this tool expects GT boxes in original-image '
                         "pixels (mmdet's order: LoadAnnotations after the "
                         'resize)')


def load_zoomdet(config: str, checkpoint: Optional[str],
                 device: str) -> nn.Module:
    """The config's detector (weights from ``checkpoint``, if any) in eval
    mode with the box-warp hook attached; raises unless it zooms."""
    model = init_detector(config, checkpoint, device=device)
    if not isinstance(model.data_preprocessor, ZoomDetDataPreprocessor):
        raise ValueError(f'{config} is not a ZoomDet config: its data '
                         'preprocessor is '
                         f'{type(model.data_preprocessor).__name__}')
    attach(model, keep_grid=True)
    return model.eval()


def box_tensor(boxes: Union[Tensor, BaseBoxes]) -> Tensor:
    """The ``(N, 4)`` tensor of mmdet boxes (a Tensor or ``BaseBoxes``)."""
    return boxes.tensor if isinstance(boxes, BaseBoxes) else boxes
