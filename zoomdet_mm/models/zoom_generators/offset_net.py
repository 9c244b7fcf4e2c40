"""OffsetNet: predicts where to magnify (paper sec. 3.2, 4.1)."""
import math
from typing import Dict, List, Optional, Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F
from mmcv.cnn import ConvModule
from mmdet.models.backbones import ResNet
from mmdet.registry import MODELS
from mmengine.logging import print_log
from mmengine.model import BaseModule
from mmengine.runner.checkpoint import CheckpointLoader
from torch import Tensor

#: Keys of a torchvision ResNet checkpoint that the truncated trunk has no
#: counterpart for (its last two stages and the classifier): dropped.
TORCHVISION_UNUSED = ('layer3.', 'layer4.', 'fc.')


@MODELS.register_module()
class OffsetNet(BaseModule):
    """A ResNet truncated after its second stage plus one convolution to the
    two offset channels ``(du, dv)``.

    With ``depth=18`` and ``out_stride=8`` this is the paper's network: the
    stem and ``layer1``/``layer2`` (10 convolutions, output stride 8) and a
    1x1 convolution, 683,330 parameters (the paper reports 683,458; its
    text does not say the kernel of the last convolution). The last
    convolution starts at zero, so training starts from the uniform grid
    and weight decay alone pulls it back toward uniform.

    Offsets are in ``ZoomGrid.from_offsets``'s unit (``grid_sample``'s
    normalised coordinates) and cover the whole (padded) input.

    Args:
        depth: ResNet depth, one of mmdet ResNet's (18, 34, 50, 101, 152).
        out_stride: output resolution, 8 (the paper's default) or 4, 2, 1
            through a light upsampling head (paper Table 6): per halving, a
            bilinear 2x upsample and a 3x3 conv-BN-ReLU, fused with
            ``layer1``'s features at stride 4.
        in_channels: input image channels.
        base_channels: width of the ResNet's first stage before expansion
            (64 in the paper; its stem has the same width). Its stages have
            ``base_channels * expansion * (1, 2)`` channels; a narrower
            network (e.g. 16) is for CPU-sized experiments.
        head_channels: channels of the upsampling head's first block (they
            halve per block, down to 16).
        norm_cfg: normalisation of the ResNet and the head.
        out_channels: output channels: 2 for offsets (or axis densities),
            1 for a saliency map (``SaliencyGenerator``: the same trunk).
        channels_last: run the network on channels-last activations, the
            memory layout in which oneDNN's CPU convolutions of a narrow
            network are fastest. The output is contiguous either way.
        smoothing: standard deviation, in output cells, of a Gaussian blur
            of the offsets (0: none). It sets how smooth the field is
            independently of how fine the input is: a field that varies
            within an object's extent shears it, and no axis-aligned box
            then fits it.
        pretrained: a torchvision-layout ResNet checkpoint for the trunk:
            ``'torchvision://resnet18'`` (ImageNet weights, as the authors'
            code), a local file or a URL, read by ``init_weights`` (through
            mmengine's ``CheckpointLoader``), never at build. Its keys are
            mapped onto the trunk by ``trunk_key_map``; a missing trunk key,
            an unknown checkpoint key or a shape mismatch is an error,
            except a stem of more input channels than the checkpoint's
            (``in_channels=6`` for ``offset_input='area_range'``), whose
            extra channels start at zero (``widen_stem``).
        init_cfg: mmengine initialisation config of the whole module.
            ``dict(type='Pretrained', checkpoint=...)``, as mmdet backbones
            take it, means ``pretrained=checkpoint``.
    """

    def __init__(self,
                 depth: int = 18,
                 out_stride: int = 8,
                 in_channels: int = 3,
                 base_channels: int = 64,
                 head_channels: int = 64,
                 norm_cfg: dict = dict(type='BN', requires_grad=True),
                 smoothing: float = 0.0,
                 out_channels: int = 2,
                 channels_last: bool = True,
                 pretrained: Optional[str] = None,
                 init_cfg: Optional[dict] = None) -> None:
        # mmengine's own Pretrained init would load a torchvision file into
        # this module unmapped and non-strict: nothing would match the
        # 'backbone.' keys, and it would only log that. Route it here.
        if isinstance(init_cfg, dict) and init_cfg.get('type') == \
                'Pretrained':
            if pretrained is not None:
                raise ValueError('OffsetNet takes pretrained= or init_cfg='
                                 "dict(type='Pretrained'), not both")
            extra = set(init_cfg) - {'type', 'checkpoint'}
            if extra or 'checkpoint' not in init_cfg:
                raise ValueError("OffsetNet init_cfg=dict(type='Pretrained')"
                                 ' takes only checkpoint=..., got '
                                 f'{dict(init_cfg)}')
            pretrained, init_cfg = init_cfg['checkpoint'], None
        super().__init__(init_cfg=init_cfg)
        if depth not in ResNet.arch_settings:
            raise ValueError(f'OffsetNet depth must be one of '
                             f'{sorted(ResNet.arch_settings)}, got {depth}')
        if base_channels < 1:
            raise ValueError('OffsetNet base_channels must be >= 1, got '
                             f'{base_channels}')
        if out_stride not in (8, 4, 2, 1):
            raise ValueError('OffsetNet out_stride must be 8, 4, 2 or 1, '
                             f'got {out_stride}')
        if smoothing < 0:
            raise ValueError(f'OffsetNet smoothing must be >= 0, got '
                             f'{smoothing}')
        self.out_stride = out_stride
        self.in_channels = in_channels
        self.smoothing = float(smoothing)
        self.channels_last = channels_last
        self.backbone = ResNet(
            depth=depth,
            in_channels=in_channels,
            base_channels=base_channels,
            num_stages=2,
            strides=(1, 2),
            dilations=(1, 1),
            out_indices=(0, 1),
            frozen_stages=-1,
            norm_cfg=norm_cfg,
            norm_eval=False,
            style='pytorch')
        self.pretrained = pretrained
        block = ResNet.arch_settings[depth][0]  # Basic- or Bottleneck
        c4 = base_channels * block.expansion
        c8 = 2 * c4
        self.up_blocks = nn.ModuleList()
        channels = c8
        stride, width = 8, head_channels
        while stride > out_stride:
            skip = c4 if stride == 8 else 0
            self.up_blocks.append(
                ConvModule(channels + skip, width, 3, padding=1,
                           norm_cfg=norm_cfg, act_cfg=dict(type='ReLU')))
            channels, stride, width = width, stride // 2, max(width // 2, 16)
        if out_channels < 1:
            raise ValueError('OffsetNet out_channels must be >= 1, got '
                             f'{out_channels}')
        self.offset_conv = nn.Conv2d(channels, out_channels, kernel_size=1)
        # Zero offsets at the start: the first iterations see the uniform
        # resize. Done here, not in init_weights, which mmengine only
        # reaches through a parent that defines it.
        nn.init.zeros_(self.offset_conv.weight)
        nn.init.zeros_(self.offset_conv.bias)

    def init_weights(self) -> None:
        """mmdet's ResNet init, then the ``pretrained`` trunk weights, then
        the zero offset convolution (training starts uniform)."""
        super().init_weights()
        if self.pretrained is not None:
            self.load_trunk(self.pretrained)
        nn.init.zeros_(self.offset_conv.weight)
        nn.init.zeros_(self.offset_conv.bias)

    def trunk_key_map(self) -> Dict[str, str]:
        """Each key of the trunk's (``self.backbone``'s) state dict -> its
        key in a torchvision ResNet checkpoint.

        mmdet's ResNet (``style='pytorch'``, no deep stem) names the stem,
        the blocks, their norms and downsample branches as torchvision does
        (``conv1``, ``bn1``, ``layer1.0.conv1``, ``layer2.0.downsample.0``),
        so the map is the identity; spelled out, so a change of the trunk
        fails loudly in ``load_trunk`` instead of loading nothing.
        """
        return {key: key for key in self.backbone.state_dict()}

    def load_trunk(self, checkpoint: str) -> None:
        """Load a torchvision-layout ResNet checkpoint into the trunk.

        Raises:
            ValueError: a trunk key the checkpoint lacks (BN
                ``num_batches_tracked`` may be absent: torchvision's files
                predate it), a checkpoint key that is neither used nor in
                ``TORCHVISION_UNUSED``, or a tensor of another shape (e.g.
                a narrower ``base_channels``, or another depth).
        """
        state = CheckpointLoader.load_checkpoint(checkpoint,
                                                 map_location='cpu')
        if isinstance(state, dict) and isinstance(state.get('state_dict'),
                                                  dict):
            state = state['state_dict']
        key_map = self.trunk_key_map()
        trunk = self.backbone.state_dict()
        missing = [k for k, src in key_map.items() if src not in state
                   and not k.endswith('num_batches_tracked')]
        used = set(key_map.values())
        unexpected = [k for k in state if k not in used
                      and not k.startswith(TORCHVISION_UNUSED)]
        if missing or unexpected:
            raise ValueError(
                f'OffsetNet: {checkpoint} does not fit the trunk (ResNet '
                f'stem + 2 stages). Trunk keys it lacks ({len(missing)}): '
                f'{_head(missing)}; checkpoint keys with no place in the '
                f'trunk ({len(unexpected)}): {_head(unexpected)}')
        state = dict(state)
        state[key_map['conv1.weight']] = widen_stem(
            state[key_map['conv1.weight']], trunk['conv1.weight'].shape[1])
        wrong = [f'{k}: checkpoint {tuple(state[src].shape)}, trunk '
                 f'{tuple(trunk[k].shape)}' for k, src in key_map.items()
                 if src in state and state[src].shape != trunk[k].shape]
        if wrong:
            raise ValueError(f'OffsetNet: {checkpoint} has other shapes '
                             f'than the trunk ({len(wrong)}): '
                             f'{_head(wrong)}')
        loaded = {k: state[src] for k, src in key_map.items() if src in state}
        self.backbone.load_state_dict(loaded, strict=False)
        print_log(f'OffsetNet: loaded {len(loaded)} trunk tensors from '
                  f'{checkpoint}', logger='current')

    def forward(self, images: Tensor) -> Tensor:
        """``(B, C, H, W)`` -> ``(B, out_channels, ceil(H / s), ceil(W /
        s))`` (offsets), ``s = out_stride``."""
        if self.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        feats: List[Tensor] = list(self.backbone(images))
        x = feats[1]
        for i, block in enumerate(self.up_blocks):
            size = feats[0].shape[-2:] if i == 0 else tuple(
                2 * d for d in x.shape[-2:])
            x = F.interpolate(x, size=size, mode='bilinear',
                              align_corners=False)
            if i == 0:
                x = torch.cat([x, feats[0]], dim=1)
            x = block(x)
        offsets = self.offset_conv(x)
        if self.smoothing > 0:
            offsets = gaussian_blur(offsets, self.smoothing)
        return offsets.contiguous()


def widen_stem(weight: Tensor, in_channels: int) -> Tensor:
    """A checkpoint's stem filters ``(O, C, k, k)`` for a stem of
    ``in_channels >= C`` inputs: its own on the first ``C`` channels, zeros
    on the rest (a ``C``-channel stem is returned as it is).

    ``offset_input='area_range'`` gives the network the footprint means,
    then their ranges: the widened stem starts as the ImageNet network on
    the means, and learns from zero how to read the ranges.
    """
    given = weight.shape[1]
    if in_channels <= given:
        return weight
    wide = weight.new_zeros((weight.shape[0], in_channels)
                            + tuple(weight.shape[2:]))
    wide[:, :given] = weight
    return wide


def _head(items: Sequence[str], n: int = 8) -> str:
    """The first ``n`` items, and how many more."""
    more = f', ... (+{len(items) - n})' if len(items) > n else ''
    return ', '.join(items[:n]) + more if items else 'none'


def gaussian_blur(field: Tensor, sigma: float) -> Tensor:
    """``(B, C, h, w)`` -> the same, blurred per channel by a separable
    Gaussian of standard deviation ``sigma`` cells (kernel radius
    ``3 sigma``), the border replicated so a constant field stays
    constant."""
    radius = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=field.dtype,
                     device=field.device)
    kernel = torch.exp(-0.5 * (x / sigma)**2)
    kernel = kernel / kernel.sum()
    c = field.shape[1]
    field = F.pad(field, (radius, radius, 0, 0), mode='replicate')
    field = F.conv2d(field, kernel.view(1, 1, 1, -1).expand(c, 1, 1, -1),
                     groups=c)
    field = F.pad(field, (0, 0, radius, radius), mode='replicate')
    return F.conv2d(field, kernel.view(1, 1, -1, 1).expand(c, 1, -1, 1),
                    groups=c)
