"""ZoomLoss: the registered wrapper of the core's ``zoom_loss``, and its
named presets."""
from typing import Any, Dict, Optional, Tuple

import torch
import torch.nn as nn
from mmdet.registry import MODELS
from torch import Tensor

from ...structures import zoom_loss

#: Named ZoomLoss settings; ``ZoomLoss(preset=name)`` starts from one and
#: explicit arguments override it.
#:
#: ``'paper'``: eq. 10 as written, a *sum* over the GT boxes of the batch of
#: ``max(log((alpha + eps) / (m + eps)), 0) ** beta`` with the best values of
#: the ablation (Fig. 4, alpha = beta = 2), every box, ``L = L_det + L_zoom``
#: (weight 1). The sum grows with the number of boxes: on dense UAV images
#: (VisDrone has about 50 GT per image) it outweighs the detection loss many
#: times at the uniform start (0.47 per box at ``m = 1``).
#:
#: ``'authors'``: the authors' released code (``saliency_loss.py`` of
#: twangnh/zoomdet_code): ``clamp(log(10 / (m + 2)), 0) ** 3``, i.e.
#: alpha = 8, eps = 2, beta = 3, on small boxes only (area <= 32 x 32) with
#: an overall factor 0.5 (config) x 0.2 (code) = 0.1. That code averages
#: over the small boxes of each image, then over the images; ZoomLoss sees
#: the batch's boxes as one vector, so ``'mean'`` (over the batch's boxes)
#: is the closest reduction: the same when every image has as many small
#: boxes. Its size test is on boxes in detector-canvas pixels, ZoomLoss's
#: on original-image pixels (see ``size_range``).
ZOOM_LOSS_PRESETS: Dict[str, Dict[str, Any]] = {
    'paper': dict(alpha=2.0, beta=2.0, eps=1e-2, loss_weight=1.0,
                  reduction='sum', size_range=None),
    'authors': dict(alpha=8.0, beta=3.0, eps=2.0, loss_weight=0.1,
                    reduction='mean', size_range=(0, 32)),
}

#: What ``ZoomLoss()`` without a preset uses: alpha = beta = 2 as the paper,
#: but the mean over boxes, so the loss scale does not grow with the number
#: of objects. Neither preset; the synthetic configs were tuned on it.
_DEFAULTS: Dict[str, Any] = dict(alpha=2.0, beta=2.0, eps=1e-2,
                                 loss_weight=1.0, reduction='mean',
                                 size_range=None)


class _FromPreset:
    """The default of an argument not given: the preset's value applies
    (or, without a preset, ``_DEFAULTS``'). A sentinel rather than None,
    as ``size_range=None`` (every box) is a value."""

    def __repr__(self) -> str:
        return 'FROM_PRESET'


FROM_PRESET: Any = _FromPreset()


@MODELS.register_module()
class ZoomLoss(nn.Module):
    """Object zooming loss (paper eq. 10) with a weight and a size range.

    Args:
        preset: ``'paper'``, ``'authors'`` (see ``ZOOM_LOSS_PRESETS``) or
            None: the values the other arguments start from. Arguments given
            explicitly override it.
        alpha: magnification at which the loss vanishes (default 2).
        beta: exponent (default 2).
        eps: keeps the loss finite at zero magnification (default 0.01).
        loss_weight: multiplies the loss (default 1).
        reduction: ``'mean'`` over the boxes of the batch (default), or
            ``'sum'`` (the paper's eq. 10).
        size_range: ``(lo, hi)``: the loss applies to GT boxes with
            ``lo <= sqrt(w * h) < hi``, measured in original-image pixels
            (COCO's size convention). ``None`` (default): every box.
    """

    def __init__(self,
                 preset: Optional[str] = None,
                 alpha: float = FROM_PRESET,
                 beta: float = FROM_PRESET,
                 eps: float = FROM_PRESET,
                 loss_weight: float = FROM_PRESET,
                 reduction: str = FROM_PRESET,
                 size_range: Optional[Tuple[float, float]] = FROM_PRESET
                 ) -> None:
        super().__init__()
        if preset is not None and preset not in ZOOM_LOSS_PRESETS:
            raise ValueError(f'ZoomLoss preset must be one of '
                             f'{sorted(ZOOM_LOSS_PRESETS)} or None, got '
                             f'{preset!r}')
        given = dict(alpha=alpha, beta=beta, eps=eps,
                     loss_weight=loss_weight, reduction=reduction,
                     size_range=size_range)
        values = dict(_DEFAULTS if preset is None else
                      ZOOM_LOSS_PRESETS[preset])
        values.update({k: v for k, v in given.items()
                       if v is not FROM_PRESET})
        alpha, beta, eps = values['alpha'], values['beta'], values['eps']
        loss_weight, reduction = values['loss_weight'], values['reduction']
        size_range = values['size_range']
        # validated once here: a bad config fails at build, not mid-run
        zoom_loss(torch.ones(1), alpha, beta, eps, reduction)
        if loss_weight < 0:
            raise ValueError(f'ZoomLoss loss_weight must be >= 0, got '
                             f'{loss_weight}')
        if size_range is not None and not (len(size_range) == 2
                                           and size_range[0] < size_range[1]):
            raise ValueError('ZoomLoss size_range must be (lo, hi) with '
                             f'lo < hi, got {size_range}')
        self.preset = preset
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self.loss_weight = loss_weight
        self.reduction = reduction
        self.size_range = None if size_range is None else tuple(size_range)

    def extra_repr(self) -> str:
        return (f'preset={self.preset!r}, alpha={self.alpha}, '
                f'beta={self.beta}, eps={self.eps}, '
                f'loss_weight={self.loss_weight}, '
                f'reduction={self.reduction!r}, '
                f'size_range={self.size_range}')

    def applies_to(self, sizes: Tensor) -> Tensor:
        """``(N,)`` box sizes ``sqrt(w * h)`` (original pixels) -> ``(N,)``
        bool: which boxes the loss is computed on."""
        if self.size_range is None:
            return torch.ones_like(sizes, dtype=torch.bool)
        lo, hi = self.size_range
        return (sizes >= lo) & (sizes < hi)

    def forward(self, magnification: Tensor) -> Tensor:
        """``(N,)`` zoom ratios of the boxes it applies to -> scalar."""
        return self.loss_weight * zoom_loss(magnification, self.alpha,
                                            self.beta, self.eps,
                                            self.reduction)
