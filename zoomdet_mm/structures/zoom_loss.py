"""The object zooming loss (paper eq. 10)."""
import torch
from torch import Tensor

_REDUCTIONS = ('mean', 'sum', 'none')


def zoom_loss(magnification: Tensor, alpha: float = 2.0, beta: float = 2.0,
              eps: float = 1e-2, reduction: str = 'mean') -> Tensor:
    """``max(log((alpha + eps) / (m + eps)), 0) ** beta`` per box.

    Zero once a box is magnified ``alpha`` times (``m >= alpha``, relative to
    the uniform resize), growing as ``m`` falls. The paper's best values
    (Fig. 4) are ``alpha = 2, beta = 2``, summed over boxes (eq. 10). The
    authors' released code uses ``log(10 / (m + 2)) ** 3``: ``alpha=8,
    eps=2, beta=3``, averaged over boxes. ``ZoomLoss``'s presets
    (``ZOOM_LOSS_PRESETS`` in ``zoomdet_mm.models``) name both.

    Args:
        magnification: ``(N,)`` zoom ratios ``m >= 0``.
        alpha: magnification at which the loss vanishes, > 0.
        beta: exponent, > 0 (focal-like down-weighting near ``alpha``).
        eps: > 0; keeps the loss finite at ``m = 0`` (there it is
            ``log((alpha + eps) / eps) ** beta``, 28.2 at the defaults) and
            bounds the gradient, ``beta * log(.)**(beta-1) / (m + eps)``.
        reduction: ``'mean'`` over boxes (default, so the loss scale does
            not grow with the number of objects; 0 for no boxes; the
            authors' code), ``'sum'`` (the paper's eq. 10) or ``'none'``.

    Returns:
        a scalar, or ``(N,)`` for ``reduction='none'``.
    """
    if alpha <= 0 or beta <= 0 or eps <= 0:
        raise ValueError('zoom_loss needs alpha > 0, beta > 0 and eps > 0, '
                         f'got alpha={alpha}, beta={beta}, eps={eps}')
    if reduction not in _REDUCTIONS:
        raise ValueError(f'reduction must be one of {_REDUCTIONS}, '
                         f'got {reduction!r}')
    gap = torch.log((alpha + eps) / (magnification + eps)).clamp(min=0)
    positive = gap > 0
    # pow of an exact 0 has an infinite or NaN derivative for beta < 1.
    loss = torch.where(positive, torch.where(positive, gap, 1.0)**beta, 0.0)
    if reduction == 'sum':
        return loss.sum()
    if reduction == 'mean':
        return loss.sum() / max(loss.numel(), 1)
    return loss
