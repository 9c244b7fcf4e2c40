import copy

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


@pytest.mark.parametrize('stride', [8, 2])
def test_channels_last_computes_the_same_network(stride):
    """The memory layout is a speed choice only: with the same weights both
    layouts give the offsets and gradients of a float64 reference, and the
    output is contiguous."""
    torch.manual_seed(0)
    net = build(base_channels=16, out_stride=stride, smoothing=1.0,
                channels_last=False)
    torch.nn.init.normal_(net.offset_conv.weight, std=0.1)
    x = torch.rand(2, 3, 64, 96)

    def run(net, x):
        net.zero_grad()
        out = net(x)
        weights = torch.linspace(-1, 1, out.numel(), dtype=out.dtype)
        (out * weights.view_as(out)).sum().backward()
        return out, {k: p.grad.clone() for k, p in net.named_parameters()}

    ref_out, ref_grads = run(copy.deepcopy(net).double(), x.double())
    for channels_last in (False, True):
        net.channels_last = channels_last
        out, grads = run(net, x)
        assert out.is_contiguous()
        torch.testing.assert_close(out.double(), ref_out, atol=1e-5,
                                   rtol=1e-4)
        for name, grad in grads.items():
            # float32 sums of many cancelling terms: relative to the
            # largest entry (a layout error is of the gradient's size)
            scale = ref_grads[name].abs().max()
            torch.testing.assert_close(grad.double() / scale,
                                       ref_grads[name] / scale, atol=1e-3,
                                       rtol=0)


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
    from zoomdet_mm.models.zoom_generators.offset_net import gaussian_blur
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


# ----------------------------------------------------------------------
# ImageNet trunk weights from a torchvision-layout ResNet checkpoint
# ----------------------------------------------------------------------
def torchvision_resnet18_state(seed: int = 0) -> dict:
    """A stand-in for torchvision's resnet18 file: its key names and shapes
    (mmdet's 4-stage ResNet-18 has torchvision's layout, plus the 1000-way
    ``fc``), no ``num_batches_tracked`` (torchvision's files predate it),
    every tensor distinct random values."""
    from mmdet.models.backbones import ResNet
    gen = torch.Generator().manual_seed(seed)
    state = {k: torch.randn(v.shape, generator=gen)
             for k, v in ResNet(depth=18).state_dict().items()
             if not k.endswith('num_batches_tracked')}
    state['fc.weight'] = torch.randn(1000, 512, generator=gen)
    state['fc.bias'] = torch.randn(1000, generator=gen)
    return state


def save(state: dict, tmp_path) -> str:
    path = str(tmp_path / 'resnet18.pth')
    torch.save(state, path)
    return path


def assert_trunk_is(net, state: dict) -> None:
    """Every trunk tensor is the checkpoint's, and every checkpoint tensor
    of the stem, layer1 and layer2 went into the trunk."""
    trunk = net.backbone.state_dict()
    loaded = [k for k in trunk if not k.endswith('num_batches_tracked')]
    for key in loaded:
        assert torch.equal(trunk[key], state[key]), key
    assert sorted(loaded) == sorted(
        k for k in state if not k.startswith(('layer3.', 'layer4.', 'fc.')))
    assert len(loaded) == 50  # 10 convs, 10 BNs x (weight, bias, 2 stats)
    assert torch.equal(net.offset_conv.weight,
                       torch.zeros_like(net.offset_conv.weight))


@pytest.mark.parametrize('how', ['init_cfg', 'pretrained'])
def test_trunk_loads_a_torchvision_resnet18(tmp_path, how):
    state = torchvision_resnet18_state()
    path = save(state, tmp_path)
    net = build(init_cfg=dict(type='Pretrained', checkpoint=path)
                ) if how == 'init_cfg' else build(pretrained=path)
    assert net.pretrained == path
    # nothing is read at build
    assert not torch.equal(net.backbone.conv1.weight, state['conv1.weight'])
    net.init_weights()
    assert_trunk_is(net, state)


def torchvision_resnet18_layout() -> dict:
    """``torchvision.models.resnet18().state_dict()``'s names and shapes,
    written out from torchvision's ``ResNet`` / ``BasicBlock`` (without
    importing it): BN layers with ``num_batches_tracked``, a 1 x 1
    ``downsample`` in the first block of layers 2-4, the 1000-way ``fc``."""
    shapes = {'conv1.weight': (64, 3, 7, 7)}

    def bn(name: str, channels: int) -> None:
        for key in ('weight', 'bias', 'running_mean', 'running_var'):
            shapes[f'{name}.{key}'] = (channels, )
        shapes[f'{name}.num_batches_tracked'] = ()

    bn('bn1', 64)
    inplanes = 64
    for layer, planes in enumerate((64, 128, 256, 512), start=1):
        for block in range(2):
            name = f'layer{layer}.{block}'
            shapes[f'{name}.conv1.weight'] = (planes, inplanes, 3, 3)
            bn(f'{name}.bn1', planes)
            shapes[f'{name}.conv2.weight'] = (planes, planes, 3, 3)
            bn(f'{name}.bn2', planes)
            if block == 0 and layer > 1:
                shapes[f'{name}.downsample.0.weight'] = (planes, inplanes, 1,
                                                         1)
                bn(f'{name}.downsample.1', planes)
            inplanes = planes
    shapes['fc.weight'], shapes['fc.bias'] = (1000, 512), (1000, )
    gen = torch.Generator().manual_seed(4)
    return {k: torch.tensor(7, dtype=torch.long) if k.endswith(
        'num_batches_tracked') else torch.rand(v, generator=gen)
        for k, v in shapes.items()}


def test_trunk_loads_torchvisions_own_layout(tmp_path):
    state = torchvision_resnet18_layout()
    assert len(state) == 122  # torchvision's resnet18 state dict
    net = build(pretrained=save(state, tmp_path))
    net.init_weights()
    trunk = net.backbone.state_dict()
    for key, value in trunk.items():
        assert torch.equal(value, state[key]), key


def test_torchvision_url_is_only_read_by_init_weights(monkeypatch):
    """A config pointing at torchvision:// builds offline; init_weights
    asks mmengine's loader for exactly that name."""
    from mmengine.runner.checkpoint import CheckpointLoader
    asked = []
    state = torchvision_resnet18_state(seed=1)

    def fake_load(filename, map_location=None, logger='current'):
        asked.append((filename, map_location))
        return {'state_dict': state}  # the wrapped form loads the same

    monkeypatch.setattr(CheckpointLoader, 'load_checkpoint', fake_load)
    net = build(init_cfg=dict(type='Pretrained',
                              checkpoint='torchvision://resnet18'))
    assert asked == []
    net.init_weights()
    assert asked == [('torchvision://resnet18', 'cpu')]
    assert_trunk_is(net, state)


def test_a_checkpoint_that_does_not_fit_names_the_keys(tmp_path):
    state = torchvision_resnet18_state()
    lacking = dict(state)
    del lacking['layer2.1.conv2.weight']
    net = build(pretrained=save(lacking, tmp_path))
    with pytest.raises(ValueError, match=r'lacks \(1\): layer2\.1\.conv2'):
        net.init_weights()
    extra = dict(state, **{'layer2.0.conv3.weight': torch.zeros(1)})
    net = build(pretrained=save(extra, tmp_path))
    with pytest.raises(ValueError,
                       match=r'no place in the trunk \(1\): layer2\.0\.conv3'):
        net.init_weights()
    narrow = build(base_channels=16, pretrained=save(state, tmp_path))
    with pytest.raises(ValueError, match=r'conv1\.weight: checkpoint '
                       r'\(64, 3, 7, 7\), trunk \(16, 3, 7, 7\)'):
        narrow.init_weights()


def test_pretrained_given_twice_is_an_error(tmp_path):
    with pytest.raises(ValueError, match='not both'):
        build(pretrained='a.pth',
              init_cfg=dict(type='Pretrained', checkpoint='b.pth'))
    with pytest.raises(ValueError, match='checkpoint'):
        build(init_cfg=dict(type='Pretrained', checkpoint='a.pth',
                            prefix='backbone.'))


def test_a_wider_stem_takes_the_rgb_filters_and_zeros(tmp_path):
    """offset_input='area_range' (6 channels: means, then ranges) from an
    ImageNet checkpoint: the means' filters are the checkpoint's, the
    ranges' start at zero, so the network starts as the pretrained one on
    the means."""
    state = torchvision_resnet18_state()
    net = build(in_channels=6, pretrained=save(state, tmp_path))
    net.init_weights()
    stem = net.backbone.conv1.weight
    assert torch.equal(stem[:, :3], state['conv1.weight'])
    assert torch.equal(stem[:, 3:], torch.zeros_like(stem[:, 3:]))
    assert_trunk_is(net, dict(state, **{'conv1.weight': stem}))
    rgb = build(pretrained=save(state, tmp_path))
    rgb.init_weights()
    means, ranges = torch.rand(1, 3, 32, 48), torch.rand(1, 3, 32, 48)
    assert torch.allclose(net.backbone.conv1(torch.cat([means, ranges], 1)),
                          rgb.backbone.conv1(means), atol=1e-6)


def test_a_narrower_stem_than_the_checkpoint_is_an_error(tmp_path):
    with pytest.raises(ValueError, match='conv1.weight: checkpoint'):
        build(in_channels=1, pretrained=save(
            torchvision_resnet18_state(), tmp_path)).init_weights()
