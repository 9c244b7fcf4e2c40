"""RandomOffsets: the random-warp control of the learned zoom."""
import pytest
import torch

from mmdet.registry import MODELS


def build(**kwargs):
    import zoomdet_mm  # noqa: F401
    return MODELS.build(dict(type='RandomOffsets', **kwargs))


def test_random_smooth_in_training_zero_at_test():
    warp = build(std=0.02, cells=(3, 4), seed=5)
    images = torch.zeros(2, 3, 96, 128)
    train = warp.train()(images)
    assert train.shape == (2, 2, 12, 16)
    # random, different per image, of the asked scale and smooth
    assert not torch.equal(train[0], train[1])
    assert 0.005 < train.std() < 0.05
    # smooth: a neighbour differs by a fraction of the range (white noise
    # per cell would differ by about the range itself)
    assert train.diff(dim=-1).abs().max() < 0.4 * train.abs().max()
    test = warp.eval()(images)
    assert torch.equal(test, torch.zeros_like(test))


def test_own_generator_leaves_the_global_stream_alone():
    warp = build(seed=1).train()
    state = torch.get_rng_state()
    first = warp(torch.zeros(1, 3, 64, 64))
    assert torch.equal(torch.get_rng_state(), state)
    again = build(seed=1).train()(torch.zeros(1, 3, 64, 64))
    assert torch.equal(first, again)
    assert not torch.equal(first, warp(torch.zeros(1, 3, 64, 64)))


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match='std'):
        build(std=-1.0)
