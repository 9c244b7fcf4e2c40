import pytest
import torch

from mmdet.registry import MODELS


def build(**kwargs):
    import zoomdet_mm  # noqa: F401
    return MODELS.build(dict(type='OffsetNet', **kwargs))


def test_paper_network_parameters_and_stride():
    net = build()
    assert sum(p.numel() for p in net.parameters()) == 683_330
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    # paper: 11 convolutions, 10 of the ResNet (stem, layer1, layer2 with
    # its downsample) and 1 for the offsets
    assert len(convs) == 11
    out = net(torch.rand(2, 3, 100, 167))
    assert out.shape == (2, 2, 13, 21)


def test_starts_at_zero_offsets_and_learns():
    net = build()
    out = net(torch.rand(1, 3, 64, 64))
    assert torch.equal(out, torch.zeros_like(out))
    out.sum().backward()
    assert net.offset_conv.weight.grad.abs().sum() > 0


@pytest.mark.parametrize('stride', [4, 2, 1])
def test_upsampling_heads(stride):
    out = build(out_stride=stride)(torch.rand(1, 3, 64, 96))
    assert out.shape == (1, 2, 64 // stride, 96 // stride)


@pytest.mark.parametrize('depth', [34, 50])
def test_other_depths(depth):
    assert build(depth=depth)(torch.rand(1, 3, 32, 32)).shape == (1, 2, 4, 4)


def test_pretrained_loads_from_a_local_file(tmp_path):
    net = build()
    state = {k[len('backbone.'):]: torch.full_like(v, 0.5)
             for k, v in net.state_dict().items()
             if k.startswith('backbone.') and v.is_floating_point()}
    path = tmp_path / 'resnet18.pth'
    torch.save(state, path)
    net = build(pretrained=str(path))
    assert not torch.allclose(net.backbone.conv1.weight, torch.tensor(0.5))
    net.init_weights()
    assert torch.allclose(net.backbone.conv1.weight, torch.tensor(0.5))
    assert torch.equal(net.offset_conv.weight,
                       torch.zeros_like(net.offset_conv.weight))


@pytest.mark.parametrize('kwargs', [dict(depth=20), dict(out_stride=3)])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        build(**kwargs)


@pytest.mark.parametrize('stride', [8, 4])
def test_narrow_network(stride):
    net = build(base_channels=16, out_stride=stride)
    stages = [m for m in net.backbone.modules()
              if isinstance(m, torch.nn.Conv2d)]
    assert stages[0].out_channels == 16 and stages[-1].out_channels == 32
    out = net(torch.rand(1, 3, 64, 96))
    assert out.shape == (1, 2, 64 // stride, 96 // stride)
    if stride == 8:  # a quarter of the width: about 1/16 of the weights
        assert sum(p.numel() for p in net.parameters()) < 683_330 / 12


def test_bad_width_names_the_argument():
    with pytest.raises(ValueError, match='base_channels'):
        build(base_channels=0)


def _non_zero(net):
    torch.nn.init.normal_(net.offset_conv.weight, std=0.1)
    torch.nn.init.normal_(net.offset_conv.bias, std=0.1)
    return net


def test_gaussian_blur_matches_a_brute_force_reference():
    from zoomdet_mm.models.offset_net import gaussian_blur
    torch.manual_seed(0)
    field = torch.randn(2, 2, 9, 13, dtype=torch.float64)
    sigma = 1.3
    out = gaussian_blur(field, sigma)
    radius = 4
    offsets = torch.arange(-radius, radius + 1, dtype=torch.float64)
    weight = torch.exp(-0.5 * (offsets / sigma)**2)
    want = torch.zeros_like(field)
    for i in range(9):
        for j in range(13):
            total = 0.0
            for a, wa in zip(offsets.long(), weight):
                for b, wb in zip(offsets.long(), weight):
                    y = min(max(i + a, 0), 8)  # the border replicated
                    x = min(max(j + b, 0), 12)
                    want[..., i, j] += wa * wb * field[..., y, x]
                    total += wa * wb
            want[..., i, j] /= total
    torch.testing.assert_close(out, want)
    constant = torch.full((1, 2, 5, 7), 0.3, dtype=torch.float64)
    torch.testing.assert_close(gaussian_blur(constant, 2.0), constant)


def test_smoothing_blurs_the_output():
    torch.manual_seed(0)
    net = _non_zero(build(base_channels=8))
    smooth = build(base_channels=8, smoothing=1.5)
    smooth.load_state_dict(net.state_dict())
    image = torch.rand(1, 3, 128, 128)
    rough, soft = net(image), smooth(image)
    assert soft.shape == rough.shape
    # neighbouring cells differ less
    assert soft.diff(dim=-1).abs().mean() < 0.5 * rough.diff(
        dim=-1).abs().mean()
    with pytest.raises(ValueError, match='smoothing'):
        build(smoothing=-1.0)
