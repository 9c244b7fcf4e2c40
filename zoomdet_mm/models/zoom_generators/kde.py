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
from mmdet.structures.bbox import BaseBoxes, get_box_tensor
from mmengine.logging import print_log
from torch import Tensor

from ...structures import ZoomFrame, ZoomGrid, box_kde
from .base import ZoomGenerator, ZoomLayout
from .saliency import check_lattice, lattice_grid

TEST_SALIENCIES = ('prior', 'uniform', 'gt', 'previous')

#: The metainfo keys a test sample may carry for the KDE: its own test
#: saliency (one of ``TEST_SALIENCIES``, over the generator's), and the
#: previous pass's detections, ``(N, 4)`` xyxy in source pixels (and their
#: ``(N,)`` scores, kept for the record).
SALIENCY_KEY = 'zoom_test_saliency'
PREVIOUS_BOXES_KEY = 'zoom_previous_boxes'
PREVIOUS_SCORES_KEY = 'zoom_previous_scores'

_NO_PREVIOUS = (
    "KDEGenerator test_saliency='previous' makes each image's zoom from "
    "the previous pass's detections, its sample's metainfo "
    f'{PREVIOUS_BOXES_KEY!r} ((N, 4) xyxy boxes in source pixels, the '
    'pixels of the image the test pipeline made), and samples {missing} '
    'have none: test the detector in two passes with model = dict(type='
    "'TwoPassZoomDetector', detector=<the detector's dict>) (mmdet's "
    'tools/test.py runs it), or set the boxes yourself with '
    f'sample.set_metainfo(dict({PREVIOUS_BOXES_KEY}=boxes)) (e.g. the '
    "previous video frame's), or use test_saliency='prior' / 'uniform'")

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
    what stands in for them, for every sample that does not say itself:
    a sample's metainfo ``zoom_test_saliency`` (one of the same values)
    overrides it for that image (``TwoPassZoomDetector`` sets it on each
    of its passes).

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
            sample's ``scale_factor``); ``'previous'``: the detections of
            a previous pass (FOVEA's KDE-I), each sample's metainfo
            ``zoom_previous_boxes``, ``(N, 4)`` xyxy in source pixels
            (where the GT is while the grid is made in training, so the
            test KDE is the training one of the same boxes, unjittered),
            put there by ``TwoPassZoomDetector`` (or by a caller, e.g. from
            the previous video frame); no box gives the uniform grid.
        prior: a JSON file of ``tools/analysis/kde_prior.py`` (its lattice
            must be ``lattice``), read at build, or at the first test if
            it does not exist yet (a warning at build: a config builds
            without its data); needed for ``test_saliency='prior'`` at test
            only.
    """

    #: It reads ``zoom_previous_boxes`` (``TwoPassZoomDetector`` wraps it).
    reads_previous_boxes = True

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
        if training:
            boxes = self.gt_boxes(samples, batch, training)
            saliency = self._box_saliency(boxes, layout.src_shapes, device)
        else:
            saliency = self._test_saliency(samples, layout, device)
        return lattice_grid(saliency, self.fwhm, self.separable, layout,
                            self.padding)

    def _box_saliency(self, boxes: Sequence[Tensor],
                      src_shapes: Sequence[Tuple[int, int]],
                      device: torch.device) -> Tensor:
        """The ``(B, m, n)`` KDE of each image's boxes (source pixels)."""
        with torch.autocast(device_type=device.type, enabled=False):
            return box_kde([b.to(device) for b in boxes], src_shapes,
                           self.lattice, self.bandwidth.to(device).float(),
                           self.amplitude.to(device).float())

    def _prior_map(self, device: torch.device) -> Tensor:
        """The ``(1, m, n)`` prior saliency (read now if it was written
        after the build)."""
        if self.prior_saliency is None:
            if self.prior_path is None:
                raise ValueError(
                    "KDEGenerator test_saliency='prior' needs a prior "
                    'file, and none was given: ' + self._prior_fix())
            self._load_prior()  # written after the build
        return self.prior_saliency.to(device)[None]

    def sample_saliencies(self, samples: Optional[Sequence[DetDataSample]],
                          batch: int) -> List[str]:
        """The test saliency of each image: its sample's
        ``zoom_test_saliency``, else ``test_saliency``."""
        if samples is None:
            return [self.test_saliency] * batch
        if len(samples) != batch:
            raise ValueError(f'KDEGenerator got {len(samples)} data samples '
                             f'for a batch of {batch} images')
        modes = [s.metainfo.get(SALIENCY_KEY, self.test_saliency)
                 for s in samples]
        bad = {i: m for i, m in enumerate(modes) if m not in TEST_SALIENCIES}
        if bad:
            raise ValueError(
                f'KDEGenerator: samples {sorted(bad)} have {SALIENCY_KEY} '
                f'{sorted(set(map(repr, bad.values())))}, which is not one '
                f'of {TEST_SALIENCIES}')
        return modes

    def _test_saliency(self, samples: Optional[Sequence[DetDataSample]],
                       layout: ZoomLayout, device: torch.device) -> Tensor:
        """The ``(B, m, n)`` test saliency, each image by its
        ``sample_saliencies`` (the images of one kind at once)."""
        batch = len(layout.src_shapes)
        m, n = self.lattice
        modes = self.sample_saliencies(samples, batch)
        maps: List[Optional[Tensor]] = [None] * batch
        for mode in dict.fromkeys(modes):
            index = [i for i, x in enumerate(modes) if x == mode]
            if mode == 'uniform':
                part = torch.ones(len(index), m, n, device=device)
            elif mode == 'prior':
                part = self._prior_map(device).expand(len(index), m, n)
            else:
                boxes = (self.gt_boxes(samples, batch, False, index)
                         if mode == 'gt' else
                         self.previous_boxes(samples, batch, index))
                part = self._box_saliency(
                    boxes, [layout.src_shapes[i] for i in index], device)
            if len(index) == batch:
                return part
            for k, i in enumerate(index):
                maps[i] = part[k].float()
        return torch.stack(maps)

    def previous_boxes(self, samples: Optional[Sequence[DetDataSample]],
                       batch: int, index: Optional[Sequence[int]] = None
                       ) -> List[Tensor]:
        """The ``(N, 4)`` previous-pass boxes (source pixels) of the
        samples ``index`` (all by default): their metainfo
        ``zoom_previous_boxes``.

        Raises:
            ValueError: naming the fix, for samples without them, or with
                boxes that are not finite ``(N, 4)``.
        """
        if samples is None or len(samples) != batch:
            raise ValueError(_NO_PREVIOUS.format(
                missing='(all: no data samples given)'))
        index = range(batch) if index is None else index
        missing = [i for i in index
                   if PREVIOUS_BOXES_KEY not in samples[i].metainfo]
        if missing:
            raise ValueError(_NO_PREVIOUS.format(missing=missing))
        out = []
        for i in index:
            b = samples[i].metainfo[PREVIOUS_BOXES_KEY]
            b = get_box_tensor(b) if isinstance(b, BaseBoxes) else b
            b = torch.as_tensor(b).detach().float()
            if b.numel() == 0:
                b = b.reshape(0, 4)
            if b.ndim != 2 or b.shape[1] != 4 or not bool(
                    torch.isfinite(b).all()):
                raise ValueError(
                    f"KDEGenerator: sample {i}'s {PREVIOUS_BOXES_KEY} must "
                    'be finite (N, 4) xyxy boxes in source pixels, got '
                    f'shape {tuple(b.shape)}')
            out.append(b)
        return out

    def gt_boxes(self, samples: Optional[Sequence[DetDataSample]],
                 batch: int, training: bool,
                 index: Optional[Sequence[int]] = None) -> List[Tensor]:
        """The ``(N, 4)`` GT boxes in source pixels of the samples
        ``index`` (all by default): jittered in training; at test (the
        oracle) scaled from original-image pixels by the sample's
        ``scale_factor``."""
        what = 'training' if training else "test_saliency='gt'"
        if samples is None or len(samples) != batch:
            raise ValueError(f'KDEGenerator {what} needs the batch\'s data '
                             'samples with their gt_instances')
        index = range(batch) if index is None else index
        missing = [i for i in index if 'gt_instances' not in samples[i]
                   or 'bboxes' not in samples[i].gt_instances]
        if missing:
            raise ValueError(
                f'KDEGenerator {what} needs gt_instances.bboxes, samples '
                f'{missing} have none' + (
                    '' if training else ': load the annotations in the '
                    "test pipeline (LoadAnnotations), or use "
                    "test_saliency='prior' / 'uniform'"))
        out = []
        for s in (samples[i] for i in index):
            b = get_box_tensor(s.gt_instances.bboxes).detach().float()
            b = b.reshape(-1, 4)
            if training:
                b = self.jittered(b)
            else:
                b = ZoomFrame.of_meta(s.metainfo).from_original(b)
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
