"""Sliced inference (SAHI) with any mmdet detector, zooming or not.

An optional extra (``pip install -e .[sahi]``): ``import zoomdet_mm`` never
imports this module, and this module imports ``sahi`` at its top::

    from sahi.predict import get_sliced_prediction
    from zoomdet_mm.apis.sahi import ZoomDetSahiModel

    model = ZoomDetSahiModel(config_path='cfg.py', model_path='ckpt.pth',
                             device='cpu', confidence_threshold=0.05)
    result = get_sliced_prediction('frame.jpg', model, slice_height=576,
                                   slice_width=768)
    # result.object_prediction_list: boxes in frame.jpg's pixels

SAHI cuts the frame into slices and calls :meth:`perform_inference` on each
(an RGB array, the slice's own pixels). The detector runs its config's test
pipeline on the slice; for a ZoomDet detector the box-warp hook (attached
here) maps the zoomed canvas' boxes back to the slice, and SAHI then shifts
them by the slice's offset to the frame and merges them.
"""
import copy
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

try:
    from sahi.models.base import DetectionModel
    from sahi.prediction import ObjectPrediction
except ImportError as error:  # the extra is optional
    raise ImportError(
        'zoomdet_mm.apis.sahi needs the optional sahi package: run '
        "`pip install -e .[sahi]` (or `pip install 'zoomdet_mm[sahi]'`) "
        f'in the repository root ({error})') from error

from mmdet.apis import inference_detector, init_detector
from mmdet.utils import get_test_pipeline_cfg
from mmengine.config import Config
from mmengine.dataset import Compose
from mmengine.registry import init_default_scope

from ..engine import attach
from ..engine.box_warp import unwrap_detector, zoom_preprocessor

__all__ = ['ZoomDetSahiModel', 'predictions_to_arrays']


def _ndarray_test_pipeline(cfg: Config) -> Compose:
    """The config's test pipeline, fed a decoded BGR array.

    The first transform becomes ``LoadImageFromNDArray``: what
    ``inference_detector`` does itself, but built once here instead of once
    per slice. Everything else is the config's, ``LoadAnnotations``
    included (it loads no boxes from a bare array).
    """
    pipeline = copy.deepcopy(get_test_pipeline_cfg(cfg))
    pipeline[0]['type'] = 'mmdet.LoadImageFromNDArray'
    init_default_scope(cfg.get('default_scope', 'mmdet'))
    return Compose(pipeline)


class ZoomDetSahiModel(DetectionModel):
    """SAHI's ``DetectionModel`` around an mmdet 3.x detector.

    ZoomDet detectors (``ZoomDetDataPreprocessor``) get the box-warp hook
    (``zoomdet_mm.attach``); plain detectors run as they are. Boxes only:
    masks of instance-segmentation heads are not passed on.

    Raw predictions (``original_predictions``) are one dict per image with
    ``bboxes`` (N, 4) float32 ``xyxy`` in the input image's own pixels
    (the slice for a sliced call; mmdet's continuous convention, pixel
    ``i`` covers ``[i, i + 1)``), ``scores`` (N,) and ``labels`` (N,)
    int64, indices into the detector's ``dataset_meta['classes']``, which
    are also the SAHI category ids.

    Args:
        model_path: the checkpoint (``init_detector``'s ``checkpoint``);
            None keeps the config's initial weights.
        model: an already built detector (``init_detector``'s result, or
            any detector with a ``cfg`` attribute or ``config_path``).
        config_path: the mmdet config file.
        device: ``'cpu'``, ``'cuda:0'``, ...; None: CUDA when available.
        mask_threshold: unused (boxes only), kept for SAHI's signature.
        confidence_threshold: predictions below it are dropped before the
            merge (SAHI switches to NMS below 0.1 unless
            ``get_sliced_prediction(..., force_postprocess_type=True)``).
        category_mapping: ``{'0': name, ...}``; the detector's classes by
            default.
        category_remapping: SAHI's ``{name: new_id}``.
        load_at_init: build the detector now.
        image_size: not supported: the config's test pipeline sets the
            detector's input size.
        cfg_options: overrides merged into the config
            (``--cfg-options``-style dict).
    """

    def __init__(self,
                 model_path: Optional[str] = None,
                 model: Optional[torch.nn.Module] = None,
                 config_path: Optional[str] = None,
                 device: Optional[str] = None,
                 mask_threshold: float = 0.5,
                 confidence_threshold: float = 0.3,
                 category_mapping: Optional[Dict[str, str]] = None,
                 category_remapping: Optional[Dict[str, int]] = None,
                 load_at_init: bool = True,
                 image_size: Optional[int] = None,
                 cfg_options: Optional[dict] = None) -> None:
        if image_size is not None:
            raise ValueError(
                'ZoomDetSahiModel does not take image_size: the config\'s '
                'test pipeline (Resize / ZoomResize) sets the input size')
        self.cfg_options = cfg_options
        self.pipeline: Optional[Compose] = None
        self.num_forward_passes = 0
        self.num_degenerate_boxes = 0
        super().__init__(
            model_path=model_path, model=model, config_path=config_path,
            device=device, mask_threshold=mask_threshold,
            confidence_threshold=confidence_threshold,
            category_mapping=category_mapping,
            category_remapping=category_remapping,
            load_at_init=load_at_init, image_size=None)

    # ------------------------------------------------------------------
    # loading
    # ------------------------------------------------------------------
    def load_model(self) -> None:
        """Build the detector from ``config_path`` and ``model_path``."""
        if self.config_path is None:
            raise ValueError('ZoomDetSahiModel needs config_path (an mmdet '
                             'config file) to build the detector')
        model = init_detector(self.config_path, self.model_path,
                              device=str(self.device),
                              cfg_options=self.cfg_options)
        self.set_model(model)

    def set_model(self, model: torch.nn.Module, **kwargs: Any) -> None:
        """Use ``model``; attach the box-warp hook when it zooms.

        Args:
            model: an mmdet detector; its config is ``model.cfg``
                (``init_detector`` sets it) or ``config_path``.
            **kwargs: unused (SAHI's signature).
        """
        cfg = getattr(model, 'cfg', None)
        if cfg is None:
            if self.config_path is None:
                raise ValueError('a model without a cfg attribute needs '
                                 'config_path for its test pipeline')
            cfg = Config.fromfile(self.config_path)
            if self.cfg_options:
                cfg.merge_from_dict(self.cfg_options)
            model.cfg = cfg
        model.eval()
        if zoom_preprocessor(unwrap_detector(model)) is not None:
            # Without the hook a zooming preprocessor refuses to predict:
            # boxes would stay on the zoomed canvas.
            attach(model)
        self.model = model
        self.pipeline = _ndarray_test_pipeline(cfg)
        if not self.category_mapping:
            self.category_mapping = {
                str(i): name for i, name in enumerate(self.category_names)}

    @property
    def category_names(self) -> Tuple[str, ...]:
        """The detector's classes, in label order."""
        meta = getattr(self.model, 'dataset_meta', None) or {}
        classes = meta.get('classes')
        if classes is None:
            raise ValueError('the detector has no dataset_meta["classes"]: '
                             'give a checkpoint with dataset_meta or '
                             'category_mapping')
        return (classes, ) if isinstance(classes, str) else tuple(classes)

    @property
    def num_categories(self) -> int:
        return len(self.category_names)

    @property
    def has_mask(self) -> bool:
        return False  # boxes only

    # ------------------------------------------------------------------
    # inference
    # ------------------------------------------------------------------
    def perform_inference(self, image: np.ndarray) -> None:
        """Predict on one image; raw results to ``_original_predictions``.

        Args:
            image: (H, W, 3) uint8 RGB (SAHI's convention), or (H, W).
        """
        if self.model is None:
            raise ValueError('no detector: call load_model() first')
        if image.ndim == 2:
            image = np.repeat(image[:, :, None], 3, axis=2)
        # mmdet's pipelines expect what cv2 decodes: BGR.
        bgr = np.ascontiguousarray(image[:, :, 2::-1])
        sample = inference_detector(self.model, bgr,
                                    test_pipeline=self.pipeline)
        self.num_forward_passes += 1
        pred = sample.pred_instances
        self._original_predictions = [dict(
            bboxes=pred.bboxes.detach().float().cpu().numpy(),
            scores=pred.scores.detach().float().cpu().numpy(),
            labels=pred.labels.detach().cpu().numpy().astype(np.int64),
            shape=tuple(bgr.shape[:2]))]

    def _create_object_prediction_list_from_original_predictions(
            self,
            shift_amount_list: Optional[Sequence] = [[0, 0]],
            full_shape_list: Optional[Sequence] = None) -> None:
        """Raw predictions -> SAHI ``ObjectPrediction`` lists, per image.

        Each box is clipped to its image (SAHI rejects negative
        coordinates); a box with no area left is dropped and counted in
        ``num_degenerate_boxes``. The boxes stay in the image's pixels:
        ``shift_amount`` ([x, y] of the slice in the full frame) travels
        with each prediction, and SAHI's ``get_shifted_object_prediction``
        adds it.
        """
        shifts = _per_image(shift_amount_list) or [[0, 0]]
        shapes = _per_image(full_shape_list)
        per_image: List[List[ObjectPrediction]] = []
        for i, raw in enumerate(self._original_predictions or []):
            shift = [int(v) for v in shifts[i]]
            full_shape = (None if shapes is None else
                          [int(v) for v in shapes[i]])
            height, width = raw['shape']
            boxes = raw['bboxes'].astype(np.float64)
            boxes[:, 0::2] = boxes[:, 0::2].clip(0, width)
            boxes[:, 1::2] = boxes[:, 1::2].clip(0, height)
            keep = raw['scores'] >= self.confidence_threshold
            valid = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
            self.num_degenerate_boxes += int((keep & ~valid).sum())
            predictions = []
            for box, score, label in zip(boxes[keep & valid],
                                         raw['scores'][keep & valid],
                                         raw['labels'][keep & valid]):
                label = int(label)
                predictions.append(ObjectPrediction(
                    bbox=box.tolist(), category_id=label,
                    category_name=self.category_mapping[str(label)],
                    score=float(score), shift_amount=shift,
                    full_shape=full_shape))
            per_image.append(predictions)
        self._object_prediction_list_per_image = per_image


def _per_image(values: Optional[Sequence]) -> Optional[List[list]]:
    """SAHI passes one ``[a, b]`` or a list of them; always the list."""
    if values is None or len(values) == 0:
        return None
    if isinstance(values[0], (int, float, np.integer, np.floating)):
        return [list(values)]
    return [list(v) for v in values]


def predictions_to_arrays(predictions: Sequence[ObjectPrediction]
                          ) -> Dict[str, np.ndarray]:
    """Merged SAHI predictions as mmdet-style arrays.

    Args:
        predictions: SAHI predictions, already shifted to the full image.

    Returns:
        ``bboxes`` (N, 4) float32 ``xyxy`` in full-image pixels, ``scores``
        (N,) float32, ``labels`` (N,) int64 (SAHI category ids), sorted by
        decreasing score.
    """
    boxes = np.array([p.bbox.to_xyxy() for p in predictions],
                     np.float32).reshape(-1, 4)
    scores = np.array([p.score.value for p in predictions], np.float32)
    labels = np.array([p.category.id for p in predictions], np.int64)
    order = np.argsort(-scores, kind='stable')
    return dict(bboxes=boxes[order], scores=scores[order],
                labels=labels[order])
