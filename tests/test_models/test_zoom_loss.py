import math

import pytest
import torch

from mmdet.registry import MODELS
from zoomdet_mm.models import ZOOM_LOSS_PRESETS
from zoomdet_mm.structures import zoom_loss


def build(**kwargs):
    import zoomdet_mm  # noqa: F401
    return MODELS.build(dict(type='ZoomLoss', **kwargs))


def test_wraps_the_core_loss_with_its_weight():
    m = torch.tensor([0.5, 1.0, 3.0])
    loss = build(loss_weight=0.5)(m)
    torch.testing.assert_close(loss, 0.5 * zoom_loss(m))


def test_size_range_selects_boxes():
    sizes = torch.tensor([4.0, 31.9, 32.0, 100.0])
    assert build(size_range=(0, 32)).applies_to(sizes).tolist() == [
        True, True, False, False]
    assert build().applies_to(sizes).all()


@pytest.mark.parametrize('kwargs', [
    dict(alpha=0.0), dict(alpha=-1.0), dict(beta=0.0), dict(eps=0.0),
    dict(loss_weight=-1.0), dict(size_range=(32, 0)), dict(reduction='max')
])
def test_bad_arguments_fail_at_build(kwargs):
    with pytest.raises(ValueError):
        build(**kwargs)


# ----------------------------------------------------------------------
# presets
# ----------------------------------------------------------------------
def _eq10(m, alpha, beta, eps):
    """Paper eq. 10 per box, by hand: max(log((a + e) / (m + e)), 0) ** b."""
    return [max(math.log((alpha + eps) / (x + eps)), 0.0)**beta for x in m]


MAGNIFICATIONS = [0.0, 0.5, 1.0, 2.0, 3.0, 7.0, 8.0, 12.0]


def test_paper_preset_is_eq10_summed_over_every_box():
    loss = build(preset='paper')
    assert (loss.alpha, loss.beta, loss.eps, loss.loss_weight,
            loss.reduction, loss.size_range) == (2.0, 2.0, 1e-2, 1.0, 'sum',
                                                 None)
    m = torch.tensor(MAGNIFICATIONS, dtype=torch.float64)
    want = sum(_eq10(MAGNIFICATIONS, 2.0, 2.0, 1e-2))
    # m = 0 and 1 contribute log(201)^2 and log(2.01 / 1.01)^2; m >= 2 none
    assert want == pytest.approx(math.log(201)**2 + math.log(2.01 / 1.01)**2
                                 + math.log(2.01 / 0.51)**2)
    torch.testing.assert_close(loss(m), torch.tensor(want, dtype=m.dtype))
    # a sum: twice the boxes, twice the loss
    torch.testing.assert_close(loss(torch.cat([m, m])),
                               torch.tensor(2 * want, dtype=m.dtype))
    sizes = torch.tensor([1.0, 31.0, 32.0, 500.0])
    assert loss.applies_to(sizes).tolist() == [True] * 4


def test_authors_preset_is_their_code():
    loss = build(preset='authors')
    assert (loss.alpha, loss.beta, loss.eps, loss.loss_weight,
            loss.reduction, loss.size_range) == (8.0, 3.0, 2.0, 0.1, 'mean',
                                                 (0, 32))
    m = torch.tensor(MAGNIFICATIONS, dtype=torch.float64)
    # the authors' saliency_loss.py: clamp(log(10 / (m + 2)), 0) ** 3,
    # averaged over the small boxes, times 0.5 (config) * 0.2 (code)
    theirs = [max(math.log(10 / (x + 2)), 0.0)**3 for x in MAGNIFICATIONS]
    assert theirs == pytest.approx(_eq10(MAGNIFICATIONS, 8.0, 3.0, 2.0))
    want = 0.5 * 0.2 * sum(theirs) / len(theirs)
    assert want == pytest.approx(0.1 / 8 * (
        math.log(5)**3 + math.log(10 / 2.5)**3 + math.log(10 / 3)**3
        + math.log(10 / 4)**3 + math.log(2)**3 + math.log(10 / 9)**3))
    torch.testing.assert_close(loss(m), torch.tensor(want, dtype=m.dtype))
    sizes = torch.tensor([0.0, 31.9, 32.0, 96.0])
    assert loss.applies_to(sizes).tolist() == [True, True, False, False]


def test_no_preset_keeps_the_old_defaults():
    """ZoomLoss() is what every config without a preset relied on."""
    loss = build()
    assert loss.preset is None
    assert (loss.alpha, loss.beta, loss.eps, loss.loss_weight,
            loss.reduction, loss.size_range) == (2.0, 2.0, 1e-2, 1.0, 'mean',
                                                 None)
    m = torch.tensor(MAGNIFICATIONS, dtype=torch.float64)
    want = sum(_eq10(MAGNIFICATIONS, 2.0, 2.0, 1e-2)) / len(MAGNIFICATIONS)
    torch.testing.assert_close(loss(m), torch.tensor(want, dtype=m.dtype))


def test_explicit_arguments_override_the_preset():
    loss = build(preset='authors', loss_weight=1.0, size_range=None)
    assert (loss.alpha, loss.beta, loss.eps, loss.loss_weight,
            loss.reduction, loss.size_range) == (8.0, 3.0, 2.0, 1.0, 'mean',
                                                 None)
    loss = build(preset='paper', reduction='mean', alpha=3.0)
    assert (loss.alpha, loss.beta, loss.reduction) == (3.0, 2.0, 'mean')
    m = torch.tensor([0.0, 1.0, 4.0], dtype=torch.float64)
    want = sum(_eq10([0.0, 1.0, 4.0], 3.0, 2.0, 1e-2)) / 3
    torch.testing.assert_close(loss(m), torch.tensor(want, dtype=m.dtype))
    # the table itself is never changed by a build
    assert ZOOM_LOSS_PRESETS['paper']['alpha'] == 2.0
    assert ZOOM_LOSS_PRESETS['authors']['size_range'] == (0, 32)
    # an override is validated like any argument
    with pytest.raises(ValueError, match='loss_weight'):
        build(preset='paper', loss_weight=-1.0)


def test_bad_preset_names_the_valid_ones():
    with pytest.raises(ValueError, match=r"\['authors', 'paper'\]"):
        build(preset='eq10')
