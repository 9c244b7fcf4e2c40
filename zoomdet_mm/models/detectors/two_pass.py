"""FOVEA's test from the detector's own detections, for still images: two
passes (Thavamani et al., ICCV 2021: KDE-I, the previous frame's boxes).

Pass 1 predicts on the zoom of ``first_pass`` (the dataset prior, KDE-SD,
or the uniform grid); its detections above ``score_thr`` become each
sample's ``zoom_previous_boxes`` (source pixels), and pass 2, whose
predictions are the output, zooms on their KDE. Both passes are the inner
detector's own ``test_step``, preprocessor and box-warp hook included; the
boxes travel in fresh copies of the input samples, never as module state.
"""
import copy
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import torch.nn as nn
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import get_box_tensor
from mmengine.model import BaseModel
from mmengine.optim import OptimWrapper
from torch import Tensor

from ...structures import ZoomFrame
from ..data_preprocessors import ZoomDetDataPreprocessor
from ..zoom_generators.kde import (PREVIOUS_BOXES_KEY, PREVIOUS_SCORES_KEY,
                                  SALIENCY_KEY, TEST_SALIENCIES)

#: What pass 1 may zoom on (a sample's ``zoom_test_saliency``).
FIRST_PASSES = tuple(s for s in TEST_SALIENCIES if s != 'previous')

_INNER = 'module'


@MODELS.register_module()
class TwoPassZoomDetector(BaseModel):
    """Test a FOVEA (``KDEGenerator``) detector in two passes; train it as
    it is.

    Use: a child of the detector's config (mmdet's ``tools/test.py`` runs
    it; the ``BoxWarpHook`` stays)::

        _base_ = './my_fovea_config.py'
        model = dict(_delete_=True, type='TwoPassZoomDetector',
                     detector=_base_.model, first_pass='prior')

    ``test_step`` / ``val_step`` (and ``forward(mode='predict')``,
    ``predict``) run the inner detector's ``test_step`` twice on the same
    batch: on copies of the samples marked ``zoom_test_saliency=
    first_pass``, then on fresh copies that carry the first pass's
    detections (``zoom_previous_boxes``, ``(N, 4)`` xyxy in source pixels:
    the hook returns them in original pixels, times ``scale_factor``; and
    ``zoom_previous_scores``) and ``zoom_test_saliency='previous'``. The
    second pass's samples are returned, in original-image pixels as
    always. Whatever the generator's own ``test_saliency``, each pass says
    its own in its samples. ``train_step`` is the inner detector's
    (``forward(mode='loss')`` too, for DDP).

    The inner detector is ``self.module`` and this wrapper's own
    ``data_preprocessor`` only moves the batch to the device, so
    ``zoomdet_mm.attach`` (the ``BoxWarpHook``) follows ``module`` to the
    inner detector, like DDP's and TTA's, and hooks it there. The state
    dict is the inner detector's, without a prefix: checkpoints of the
    plain detector load into the wrapper and the wrapper's into the plain
    detector. (``mmdet.apis.init_detector`` reads ``model.backbone`` of
    the config unless given ``cfg_options``: pass ``cfg_options={}``.)

    Args:
        detector: the inner detector's config (or module), whose
            ``data_preprocessor`` is a ``ZoomDetDataPreprocessor`` with a
            generator that reads the previous boxes (``KDEGenerator``).
        first_pass: pass 1's test saliency: ``'prior'`` (the generator's
            ``prior`` file, FOVEA's KDE-SD), ``'uniform'`` (the uniform
            grid), or ``'gt'`` (the test GT, an oracle for debugging).
        score_thr: pass 1's detections with a lower score are dropped.
        max_boxes: at most this many of them (the highest scores) make
            pass 2's KDE; None: all.
        init_cfg: the wrapper's own (the inner detector keeps its own).
    """

    def __init__(self,
                 detector: Union[dict, nn.Module],
                 first_pass: str = 'prior',
                 score_thr: float = 0.3,
                 max_boxes: Optional[int] = 100,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(data_preprocessor=None, init_cfg=init_cfg)
        if first_pass not in FIRST_PASSES:
            raise ValueError(f'TwoPassZoomDetector first_pass must be one of '
                             f'{FIRST_PASSES}, got {first_pass!r}')
        if not 0 <= score_thr <= 1:
            raise ValueError('TwoPassZoomDetector score_thr must be in '
                             f'[0, 1], got {score_thr}')
        if max_boxes is not None and (int(max_boxes) != max_boxes
                                      or max_boxes < 1):
            raise ValueError('TwoPassZoomDetector max_boxes must be a '
                             f'positive integer or None, got {max_boxes}')
        module = detector if isinstance(detector, nn.Module) else \
            MODELS.build(detector)
        check_inner(module)
        self.module = module
        self.first_pass = first_pass
        self.score_thr = float(score_thr)
        self.max_boxes = None if max_boxes is None else int(max_boxes)
        self.register_state_dict_post_hook(_strip_inner_prefix)
        self.register_load_state_dict_pre_hook(_add_inner_prefix)

    # ------------------------------------------------------------------
    @property
    def dataset_meta(self) -> Optional[dict]:
        """The inner detector's (``init_detector`` sets it here)."""
        return getattr(self.module, 'dataset_meta', None)

    @dataset_meta.setter
    def dataset_meta(self, value: Optional[dict]) -> None:
        self.module.dataset_meta = value

    def train_step(self, data: Union[dict, tuple, list],
                   optim_wrapper: OptimWrapper) -> Dict[str, Tensor]:
        """The inner detector's training step, unchanged."""
        return self.module.train_step(data, optim_wrapper)

    def parse_losses(self, losses: Dict[str, Any]):
        return self.module.parse_losses(losses)

    def forward(self, inputs: Any, data_samples: Optional[list] = None,
                mode: str = 'tensor') -> Any:
        """On the batch as the dataloader gives it (this wrapper's
        preprocessor only moves it to the device): ``'predict'``: the two
        passes; ``'loss'`` / ``'tensor'``: the inner detector's
        preprocessor and forward."""
        if mode == 'predict':
            return self.predict(inputs, data_samples)
        if mode not in ('loss', 'tensor'):
            raise RuntimeError(f'Invalid mode "{mode}". Only supports loss, '
                               'predict and tensor mode')
        data = self.module.data_preprocessor(
            dict(inputs=inputs, data_samples=data_samples), mode == 'loss')
        return self.module(**data, mode=mode)

    def predict(self, inputs: Any,
                data_samples: Sequence[DetDataSample]) -> List[DetDataSample]:
        """Both passes on the batch (un-preprocessed: the inner
        detector's preprocessor zooms each pass); the samples given are
        left as they are, copies are returned with the second pass's
        predictions."""
        if data_samples is None:
            raise ValueError(
                'TwoPassZoomDetector needs the data samples of the batch (its '
                'passes carry their zoom in them): call test_step(data) with '
                "data = dict(inputs=..., data_samples=...)")
        first = [copy.deepcopy(s) for s in data_samples]
        for sample in first:
            sample.set_metainfo({SALIENCY_KEY: self.first_pass})
        first = self.module.test_step(dict(inputs=inputs,
                                           data_samples=first))
        second = []
        for sample, predicted in zip(data_samples, first):
            boxes, scores = self.previous_boxes(sample, predicted)
            sample = copy.deepcopy(sample)
            sample.set_metainfo({SALIENCY_KEY: 'previous',
                                 PREVIOUS_BOXES_KEY: boxes,
                                 PREVIOUS_SCORES_KEY: scores})
            second.append(sample)
        return self.module.test_step(dict(inputs=inputs,
                                          data_samples=second))

    def previous_boxes(self, sample: DetDataSample,
                       predicted: DetDataSample) -> Tuple[Tensor, Tensor]:
        """Pass 1's ``(N, 4)`` boxes (source pixels) and ``(N,)`` scores
        for pass 2, on the CPU: at least ``score_thr``, the ``max_boxes``
        best; ``sample`` is the input sample (its ``scale_factor`` maps
        original pixels to source pixels), ``predicted`` pass 1's output,
        in original pixels."""
        if 'pred_instances' not in predicted:
            raise RuntimeError(
                'TwoPassZoomDetector: the first pass returned a sample '
                'without pred_instances: the inner detector must predict '
                'boxes (pred_instances.bboxes / scores)')
        pred = predicted.pred_instances
        boxes = get_box_tensor(pred.bboxes).detach().float().reshape(-1, 4)
        scores = pred.scores.detach().float().reshape(-1) if (
            'scores' in pred) else boxes.new_ones(boxes.shape[0])
        keep = scores >= self.score_thr
        boxes, scores = boxes[keep], scores[keep]
        if self.max_boxes is not None and scores.numel() > self.max_boxes:
            scores, order = scores.topk(self.max_boxes)
            boxes = boxes[order]
        boxes = ZoomFrame.of_meta(sample.metainfo).from_original(boxes)
        return boxes.cpu(), scores.cpu()


def check_inner(module: nn.Module) -> None:
    """Raise, naming the fix, unless ``module`` is a detector that
    ``TwoPassZoomDetector`` can run: a ``ZoomDetDataPreprocessor`` whose
    generator reads the previous boxes, and no child named like the
    wrapper's own (its keys would be ambiguous in a checkpoint)."""
    if isinstance(module, TwoPassZoomDetector):
        raise ValueError('TwoPassZoomDetector wraps the detector, not '
                         'another TwoPassZoomDetector')
    pre = getattr(module, 'data_preprocessor', None)
    if not isinstance(pre, ZoomDetDataPreprocessor) or not pre.enabled:
        raise TypeError(
            'TwoPassZoomDetector wraps a zooming detector: its detector\'s '
            'data_preprocessor must be an enabled ZoomDetDataPreprocessor, '
            f'got {type(pre).__name__}'
            + ('' if pre is None or not hasattr(pre, 'enabled') else
               f' (enabled={pre.enabled})'))
    generator = pre.zoom_generator
    if not getattr(generator, 'reads_previous_boxes', False):
        raise TypeError(
            'TwoPassZoomDetector: the second pass zooms on the first '
            "pass's detections, which only a KDE generator reads "
            "(data_preprocessor.zoom_generator=dict(type='KDEGenerator', "
            f'...)), got {type(generator).__name__}')
    if hasattr(module, _INNER) and isinstance(getattr(module, _INNER),
                                              nn.Module):
        raise TypeError(
            f'TwoPassZoomDetector keeps the detector as .{_INNER}, and '
            f'{type(module).__name__} has a .{_INNER} of its own (a '
            'wrapper, e.g. DDP or TTA): wrap the detector itself')


def _strip_inner_prefix(module: nn.Module, state_dict: dict, prefix: str,
                        local_metadata: dict) -> None:
    """State-dict post-hook: ``<prefix>module.<key>`` -> ``<prefix><key>``
    (the wrapper itself holds no state), and the same for the version
    metadata, so that its checkpoints are the plain detector's."""
    inner = prefix + _INNER + '.'
    for key in [k for k in state_dict if k.startswith(inner)]:
        state_dict[prefix + key[len(inner):]] = state_dict.pop(key)
    metadata = getattr(state_dict, '_metadata', None)
    if metadata is not None:
        for path in [p for p in metadata
                     if p == inner[:-1] or p.startswith(inner)]:
            metadata[prefix + path[len(inner):] if path != inner[:-1]
                     else prefix[:-1]] = metadata.pop(path)


def _add_inner_prefix(module: nn.Module, state_dict: dict, prefix: str,
                      local_metadata: dict, *args) -> None:
    """Load pre-hook: ``<prefix><key>`` -> ``<prefix>module.<key>`` for
    every key (a plain detector's checkpoint, or this wrapper's), and the
    version metadata along (mmdet's heads rename old keys by it), where
    the state dict carries it."""
    inner = prefix + _INNER + '.'
    for key in [k for k in state_dict
                if k.startswith(prefix) and not k.startswith(inner)]:
        state_dict[inner + key[len(prefix):]] = state_dict.pop(key)
    metadata = getattr(state_dict, '_metadata', None)
    if metadata is not None:
        for path in [p for p in metadata if (p + '.').startswith(prefix)
                     and not (p + '.').startswith(inner)]:
            rest = path[len(prefix):]
            metadata.setdefault(inner + rest if rest else inner[:-1],
                                metadata[path])


__all__ = ['TwoPassZoomDetector', 'FIRST_PASSES']
