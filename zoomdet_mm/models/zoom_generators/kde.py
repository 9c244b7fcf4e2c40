"""FOVEA's zoom (Thavamani et al., ICCV 2021): a KDE saliency of boxes,
attracted into a grid."""
import json
import logging
import math
import os.path as osp
from typing import List, Optional, Sequence, Tuple

import torch
import torch.nn as nn
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import get_box_tensor
from mmengine.logging import print_log
from torch import Tensor

from ...structures import ZoomGrid, box_kde
from .base import ZoomGenerator, ZoomLayout
from .saliency import check_lattice, lattice_grid

TEST_SALIENCIES = ('prior', 'uniform', 'gt')

_PRIOR_FIX = ('run tools/analysis/kde_prior.py TRAIN_ANN_JSON PRIOR_JSON '
              '--bandwidth {bandwidth:g} --amplitude {amplitude:g} '
              '--lattice {m} {n} and give prior=PRIOR_JSON (or '
              "test_saliency='uniform')")


def load_prior(path: str) -> Tuple[Tuple[int, int], Tensor, dict]:
    """The lattice ``(m, n)``, the ``(m, n)`` float32 saliency and the
    whole content of a prior file written by
    ``tools/analysis/kde_prior.py``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a file without a positive, finite ``m x n`` map.
    """
    if not osp.isfile(path):
        raise FileNotFoundError(
            f'KDEGenerator prior {path!r} does not exist: write it with '
            'tools/analysis/kde_prior.py TRAIN_ANN_JSON ' + path)
    with open(path) as f:
        data = json.load(f)
    try:
        m, n = (int(s) for s in data['lattice'])
        saliency = torch.tensor(data['saliency'], dtype=torch.float32)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(
            f'KDEGenerator prior {path!r} is not a file of '
            'tools/analysis/kde_prior.py (it needs lattice: [m, n] and '
            f'saliency: m x n numbers): {e!r}') from e
    if tuple(saliency.shape) != (m, n) or not bool(
            torch.isfinite(saliency).all()) or not bool(
                (saliency > 0).all()):
        raise ValueError(
            f'KDEGenerator prior {path!r}: its saliency must be a positive, '
            f'finite {m} x {n} map (its lattice), got shape '
            f'{tuple(saliency.shape)}; write it again with '
            'tools/analysis/kde_prior.py')
    return (m, n), saliency, data


@MODELS.register_module()
class KDEGenerator(ZoomGenerator):
    """FOVEA's KDE zoom: the saliency ``1 + a sum_b g_b`` of boxes
    (``structures.saliency.box_kde``: one Gaussian per box at its centre,
    per-axis variance ``bandwidth x box side``, peak 1, plus the uniform
    floor 1), attracted into a grid (``attraction``).

    Training uses the samples' GT boxes (source pixels), jittered. At test
    (``training=False``) the boxes are unknown; ``test_saliency`` says
    what stands in for them.

    Args:
        bandwidth: source pixels: a box's Gaussian has variance
            ``bandwidth x width`` along x and ``bandwidth x height`` along
            y (FOVEA's ``bandwidth_scale``, 64).
        amplitude: ``a``, the weight of the boxes against the floor (>= 0;
            0 gives the uniform grid).
        learnable: LKDE: ``log_bandwidth`` and ``log_amplitude`` are
            parameters (``amplitude`` then > 0), trained by the detection
            and zoom losses through the grid; otherwise the generator has
            no parameters at all.
        lattice: ``(m, n)`` rows and columns of the saliency lattice.
        fwhm: the attraction kernel's full width at half maximum, lattice
            cells (FOVEA's ``attraction_fwhm``, 4).
        separable: FOVEA's separable attraction (rows and columns stay
            straight, so boxes stay boxes) or the 2-D one.
        jitter: training boxes: each GT box's centre moves by ``N(0,
            jitter x side)`` per axis and its sides scale by ``exp(N(0,
            jitter))``, drawn from the generator's own random stream
            (seeded at build), so the detector's is not consumed.
        test_saliency: ``'prior'``: the dataset-wide map of ``prior``
            (FOVEA's KDE-SD); ``'uniform'``: a constant map, the uniform
            grid; ``'gt'``: the samples' GT boxes without jitter, an oracle
            for debugging (mmdet's test pipelines load them after the
            resize, in original-image pixels: they are scaled by each
            sample's ``scale_factor``).
        prior: a JSON file of ``tools/analysis/kde_prior.py`` (its lattice
            must be ``lattice``), read at build, or at the first test if
            it does not exist yet (a warning at build: a config builds
            without its data); needed for ``test_saliency='prior'`` at test
            only.
    """

    uses_gt = True

    def __init__(self, bandwidth: float = 64.0, amplitude: float = 1.0,
                 learnable: bool = False,
                 lattice: Tuple[int, int] = (31, 51), fwhm: float = 4.0,
                 separable: bool = True, jitter: float = 0.1,
                 test_saliency: str = 'prior',
                 prior: Optional[str] = None,
                 padding: str = 'reflect') -> None:
        super().__init__()
        self.lattice = check_lattice(lattice, fwhm, 'KDEGenerator')
        if not bandwidth > 0 or not math.isfinite(bandwidth):
            raise ValueError('KDEGenerator bandwidth must be > 0 (source '
                             f'pixels), got {bandwidth}')
        low_ok = amplitude > 0 if learnable else amplitude >= 0
        if not low_ok or not math.isfinite(amplitude):
            bound = '> 0 (its log is learned)' if learnable else '>= 0'
            raise ValueError(f'KDEGenerator amplitude must be {bound}, got '
                             f'{amplitude}')
        if not jitter >= 0:
            raise ValueError(f'KDEGenerator jitter must be >= 0, got '
                             f'{jitter}')
        if test_saliency not in TEST_SALIENCIES:
            raise ValueError(f'KDEGenerator test_saliency must be one of '
                             f'{TEST_SALIENCIES}, got {test_saliency!r}')
        if padding not in ('replicate', 'reflect'):
            raise ValueError("KDEGenerator padding must be 'replicate' or "
                             f"'reflect', got {padding!r}")
        self.fwhm = float(fwhm)
        self.separable = bool(separable)
        self.padding = padding
        self.jitter = float(jitter)
        self.test_saliency = test_saliency
        self.learnable = bool(learnable)
        self.prior_path = prior
        if self.learnable:
            self.log_bandwidth = nn.Parameter(
                torch.tensor(math.log(bandwidth)))
            self.log_amplitude = nn.Parameter(
                torch.tensor(math.log(amplitude)))
        else:
            self._bandwidth, self._amplitude = float(bandwidth), float(
                amplitude)
        self.register_buffer('prior_saliency', None, persistent=False)
        if prior is not None and osp.isfile(prior):
            self._load_prior()
        elif test_saliency == 'prior':
            missing = ('without a prior file' if prior is None else
                       f'and prior {prior!r}, which does not exist (yet)')
            print_log(f"KDEGenerator: test_saliency='prior' {missing}: "
                      'validation and test will stop; '
                      + self._prior_fix(), logger='current',
                      level=logging.WARNING)
        # its own stream: the jitter leaves the detector's random numbers
        # alone (the preprocessor builds this on the zoom's stream too)
        self._generator = torch.Generator()
        self._generator.manual_seed(int(torch.randint(2**62, ())))

    def _load_prior(self) -> None:
        """Read ``prior`` into the ``prior_saliency`` buffer (on the
        device of the generator's other tensors), checking its lattice and
        the bandwidth and amplitude it was made with."""
        shape, saliency, content = load_prior(self.prior_path)
        if shape != self.lattice:
            raise ValueError(
                f'KDEGenerator prior {self.prior_path!r} has a {shape[0]} '
                f'x {shape[1]} lattice, the generator {self.lattice[0]} x '
                f'{self.lattice[1]}: ' + self._prior_fix())
        made = (content.get('bandwidth'), content.get('amplitude'))
        have = self._values()
        if not all(isinstance(a, (int, float)) and math.isclose(
                a, b, rel_tol=1e-5) for a, b in zip(made, have)):
            print_log(f'KDEGenerator: prior {self.prior_path!r} was made '
                      f'with bandwidth, amplitude = {made}, the generator '
                      f'has {have[0]:g}, {have[1]:g}; to match, '
                      + self._prior_fix(), logger='current',
                      level=logging.WARNING)
        like = next(iter(self.parameters()), None)
        self.prior_saliency = saliency if like is None else saliency.to(
            like.device)

    def _values(self) -> Tuple[float, float]:
        """``(bandwidth, amplitude)`` now, as floats."""
        with torch.no_grad():
            return float(self.bandwidth), float(self.amplitude)

    def _prior_fix(self) -> str:
        bandwidth, amplitude = self._values()
        return _PRIOR_FIX.format(bandwidth=bandwidth, amplitude=amplitude,
                                 m=self.lattice[0], n=self.lattice[1])

    @property
    def bandwidth(self) -> Tensor:
        """The bandwidth (source pixels), a scalar tensor."""
        if self.learnable:
            return self.log_bandwidth.exp()
        return torch.tensor(self._bandwidth)

    @property
    def amplitude(self) -> Tensor:
        """The amplitude ``a``, a scalar tensor."""
        if self.learnable:
            return self.log_amplitude.exp()
        return torch.tensor(self._amplitude)

    def forward(self, small: Tensor, layout: ZoomLayout,
                samples: Optional[Sequence[DetDataSample]] = None,
                training: bool = False) -> ZoomGrid:
        batch, device = len(layout.src_shapes), small.device
        m, n = self.lattice
        if training or self.test_saliency == 'gt':
            boxes = self.gt_boxes(samples, batch, training)
            with torch.autocast(device_type=device.type, enabled=False):
                saliency = box_kde(
                    [b.to(device) for b in boxes], layout.src_shapes,
                    self.lattice, self.bandwidth.to(device).float(),
                    self.amplitude.to(device).float())
        elif self.test_saliency == 'uniform':
            saliency = torch.ones(batch, m, n, device=device)
        else:
            if self.prior_saliency is None:
                if self.prior_path is None:
                    raise ValueError(
                        "KDEGenerator test_saliency='prior' needs a prior "
                        'file, and none was given: ' + self._prior_fix())
                self._load_prior()  # written after the build
            saliency = self.prior_saliency.to(device)[None].expand(
                batch, m, n)
        return lattice_grid(saliency, self.fwhm, self.separable, layout,
                            self.padding)

    def gt_boxes(self, samples: Optional[Sequence[DetDataSample]],
                 batch: int, training: bool) -> List[Tensor]:
        """Each sample's ``(N, 4)`` GT boxes in source pixels: jittered in
        training; at test (the oracle) scaled from original-image pixels
        by the sample's ``scale_factor``."""
        what = 'training' if training else "test_saliency='gt'"
        if samples is None or len(samples) != batch:
            raise ValueError(f'KDEGenerator {what} needs the batch\'s data '
                             'samples with their gt_instances')
        missing = [i for i, s in enumerate(samples)
                   if 'gt_instances' not in s or 'bboxes' not in
                   s.gt_instances]
        if missing:
            raise ValueError(
                f'KDEGenerator {what} needs gt_instances.bboxes, samples '
                f'{missing} have none' + (
                    '' if training else ': load the annotations in the '
                    "test pipeline (LoadAnnotations), or use "
                    "test_saliency='prior' / 'uniform'"))
        out = []
        for s in samples:
            b = get_box_tensor(s.gt_instances.bboxes).detach().float()
            b = b.reshape(-1, 4)
            if training:
                b = self.jittered(b)
            else:
                sx, sy = s.metainfo.get('scale_factor', (1.0, 1.0))
                b = b * b.new_tensor([sx, sy, sx, sy])
            out.append(b)
        return out

    def jittered(self, boxes: Tensor) -> Tensor:
        """``(N, 4)`` xyxy boxes with their centres moved by ``N(0, jitter
        x side)`` and their sides scaled by ``exp(N(0, jitter))``, from
        the generator's own stream (drawn on the CPU)."""
        if self.jitter == 0 or boxes.shape[0] == 0:
            return boxes
        noise = torch.randn(boxes.shape[0], 4, generator=self._generator)
        noise = noise.to(device=boxes.device, dtype=boxes.dtype)
        size = (boxes[:, 2:] - boxes[:, :2]).clamp(min=0)
        centre = (boxes[:, :2] + boxes[:, 2:]) / 2 + (
            self.jitter * size * noise[:, :2])
        size = size * torch.exp(self.jitter * noise[:, 2:])
        return torch.cat([centre - size / 2, centre + size / 2], dim=1)
