"""A seeded synthetic small-object drone dataset in COCO format.

Large aerial frames (1536 x 1152 by default) of procedurally textured water
with waves and white caps, stretches of shore with fields and clutter, and
distractors (white caps, floating debris, rocks) over which a few sparse
clusters of tiny objects of three classes are placed: ``swimmer`` (4-12 px),
``buoy`` (5-12 px) and ``boat`` (12-80 px long, oriented; the long ones
are COCO *medium*). At a detector canvas of 512 x 384, the uniform 3x
downsample leaves most objects 1-6 px across: the regime where ZoomDet's
magnification matters.

Every frame is drawn from its own generator, seeded by ``(seed, split,
index)``, so a frame does not depend on the frames before it or on the split
sizes. Three splits (:data:`SPLITS`): ``train``, ``val`` for choosing
settings, and ``test``, held out, to report on. Objects are drawn
supersampled (4x) and area-averaged, like a camera, and their boxes are the
extents of their drawn pixels (alpha >= 0.3), in mmdet's corner convention.

Layout written by :func:`make_synthetic_drone`::

    DIR/manifest.json                      generator_version, seed, spec,
                                           counts
    DIR/annotations/{train,val,test}.json  COCO
    DIR/{train,val,test}/000000.jpg ...
"""
import json
import multiprocessing
import os
import os.path as osp
import sys
import time
from dataclasses import asdict, dataclass
from typing import Callable, Dict, List, Optional, Tuple

import cv2
import numpy as np
from mmdet.datasets import CocoDataset
from mmdet.registry import DATASETS

CLASSES = ('swimmer', 'boat', 'buoy')
#: Bumped whenever a change would draw different frames: invalidates caches.
GENERATOR_VERSION = 1
#: A frame's seed holds its split's position here: new splits go at the end,
#: so the frames of the earlier ones stay the same ('test' was appended
#: without a version bump; the spec in the manifest changed with it).
SPLITS = ('train', 'val', 'test')
_SUPERSAMPLE = 4
_ALPHA_IN_BOX = 0.3


@DATASETS.register_module()
class SyntheticDroneDataset(CocoDataset):
    """The frames of :func:`make_synthetic_drone`: ``ann_file`` =
    ``annotations/{split}.json``, ``data_prefix=dict(img='{split}/')``."""

    METAINFO = {
        'classes': CLASSES,
        'palette': [(255, 160, 60), (60, 220, 255), (60, 60, 255)]
    }


@dataclass(frozen=True)
class SyntheticDroneSpec:
    """What to generate.

    Args:
        num_train / num_val / num_test: frames per split (see
            :meth:`frames`).
        width / height: frame size in pixels.
        clusters: ``(lo, hi)`` clusters per frame (inclusive).
        cluster_size: ``(lo, hi)`` objects per cluster (inclusive).
        isolated: ``(lo, hi)`` objects outside the clusters (inclusive).
        distractors: unlabelled look-alikes per megapixel.
    """
    num_train: int = 96
    num_val: int = 24
    num_test: int = 48
    width: int = 1536
    height: int = 1152
    clusters: Tuple[int, int] = (2, 4)
    cluster_size: Tuple[int, int] = (5, 12)
    isolated: Tuple[int, int] = (0, 3)
    distractors: float = 40.0

    def __post_init__(self) -> None:
        if self.width < 64 or self.height < 64:
            raise ValueError('SyntheticDroneSpec frames must be at least '
                             f'64 x 64, got {self.width} x {self.height}')
        empty = [f'num_{s}={self.frames(s)}' for s in SPLITS
                 if self.frames(s) < 1]
        if empty:
            raise ValueError('SyntheticDroneSpec needs num_train, num_val '
                             f"and num_test >= 1, got {', '.join(empty)}")

    def frames(self, split: str) -> int:
        """The number of frames of ``split``, one of :data:`SPLITS`."""
        counts = dict(train=self.num_train, val=self.num_val,
                      test=self.num_test)
        if split not in counts:
            raise ValueError(f'unknown split {split!r}: one of {SPLITS}')
        return counts[split]


# ----------------------------------------------------------------------
# backgrounds
# ----------------------------------------------------------------------
def _noise(rng: np.random.Generator, h: int, w: int, cell: float
           ) -> np.ndarray:
    """Smooth noise, zero mean and unit std, with features ``cell`` px."""
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    field = cv2.resize(rng.standard_normal((gh, gw)).astype(np.float32),
                       (w, h), interpolation=cv2.INTER_CUBIC)
    return (field - field.mean()) / (field.std() + 1e-6)


def _fractal(rng: np.random.Generator, h: int, w: int, cell: float,
             octaves: int = 4) -> np.ndarray:
    out = np.zeros((h, w), np.float32)
    for k in range(octaves):
        out += 0.5**k * _noise(rng, h, w, max(cell / 2**k, 2.0))
    return out / out.std()


def _water(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """BGR float water: a tint, slow brightness swells, wave trains.

    Drawn at half resolution (the finest wave is 7 px long) and upsampled.
    """
    full_h, full_w = h, w
    h, w = (h + 1) // 2, (w + 1) // 2
    base = np.array([rng.uniform(90, 140), rng.uniform(70, 110),
                     rng.uniform(20, 50)], np.float32)
    light = 12 * _fractal(rng, h, w, cell=w / 4)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    waves = np.zeros((h, w), np.float32)
    angle = rng.uniform(0, np.pi)
    for _ in range(3):
        a = angle + rng.normal(0, 0.25)
        period = rng.uniform(7, 18) / 2
        # the crests wander: phase warped by slow noise
        phase = 2 * np.pi * (xx * np.cos(a) + yy * np.sin(a)) / period
        phase += 2.5 * _noise(rng, h, w, cell=rng.uniform(30, 80))
        waves += np.sin(phase)
    waves *= rng.uniform(2.0, 5.0) * (1 + 0.4 * _noise(rng, h, w, w / 6))
    surface = cv2.resize(light + waves, (full_w, full_h),
                         interpolation=cv2.INTER_LINEAR)
    return base[None, None] + surface[..., None]


def _land(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """BGR float shore: fields of a few earth and vegetation tones."""
    tones = np.array([[60, 110, 90], [50, 90, 70], [90, 140, 150],
                      [70, 120, 130], [110, 160, 170]], np.float32)
    pick = _noise(rng, h, w, cell=rng.uniform(60, 140))
    index = np.clip(((pick + 2) / 4 * len(tones)).astype(int), 0,
                    len(tones) - 1)
    out = tones[index]
    out += 14 * _fractal(rng, h, w, cell=40)[..., None]
    return out


def _shore_mask(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """``(h, w)`` float in [0, 1]: 1 on land. About half the frames have a
    stretch of shore on one side."""
    if rng.random() < 0.5:
        return np.zeros((h, w), np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    a = rng.uniform(0, 2 * np.pi)
    ramp = (xx - w / 2) * np.cos(a) + (yy - h / 2) * np.sin(a)
    ramp = ramp / max(h, w) - rng.uniform(0.25, 0.45)
    ramp += 0.08 * _fractal(rng, h, w, cell=w / 5)
    return np.clip(ramp * 60, 0, 1)


# ----------------------------------------------------------------------
# sprites: (alpha, colour) patches drawn supersampled
# ----------------------------------------------------------------------
Sprite = Tuple[np.ndarray, np.ndarray]  # (h, w) alpha, (h, w, 3) BGR


def _canvas(size: float) -> Tuple[np.ndarray, np.ndarray, int]:
    side = int(np.ceil(size * 1.5)) + 4
    big = side * _SUPERSAMPLE
    return (np.zeros((big, big), np.float32),
            np.zeros((big, big, 3), np.float32), side)


def _shrink(alpha: np.ndarray, color: np.ndarray, side: int) -> Sprite:
    # premultiplied, so the colour of a half-covered pixel stays true
    a = cv2.resize(alpha, (side, side), interpolation=cv2.INTER_AREA)
    c = cv2.resize(color * alpha[..., None], (side, side),
                   interpolation=cv2.INTER_AREA)
    return a, c / np.maximum(a, 1e-6)[..., None]


def _swimmer(rng: np.random.Generator, size: float) -> Sprite:
    alpha, color, side = _canvas(size)
    s, c = _SUPERSAMPLE, side * _SUPERSAMPLE / 2
    # splash ring, head, shoulders
    cv2.circle(alpha, (int(c), int(c)), int(size * s / 2), 0.55, -1)
    color[alpha > 0] = (235, 240, 240)
    skin = np.array([rng.uniform(60, 120), rng.uniform(90, 150),
                     rng.uniform(140, 210)], np.float32)
    axes = (int(size * s * 0.32), int(size * s * 0.2))
    angle = rng.uniform(0, 180)
    body = np.zeros_like(alpha)
    cv2.ellipse(body, (int(c), int(c)), axes, angle, 0, 360, 1.0, -1)
    color[body > 0] = skin
    alpha[body > 0] = 1.0
    head = (int(c + 0.2 * size * s * np.cos(np.radians(angle))),
            int(c + 0.2 * size * s * np.sin(np.radians(angle))))
    cv2.circle(color, head, max(1, int(size * s * 0.14)),
               (30, 40, 50) if rng.random() < 0.6 else (40, 170, 230), -1)
    return _shrink(alpha, color, side)


def _buoy(rng: np.random.Generator, size: float) -> Sprite:
    alpha, color, side = _canvas(size)
    s, c = _SUPERSAMPLE, int(side * _SUPERSAMPLE / 2)
    r = int(size * s / 2)
    paint = [(40, 60, 230), (30, 140, 250), (40, 220, 250)][rng.integers(3)]
    cv2.circle(alpha, (c, c), r, 1.0, -1)
    cv2.circle(color, (c, c), r, paint, -1)
    # shaded side and a glint
    shade = np.zeros_like(alpha)
    cv2.circle(shade, (c + r // 3, c + r // 3), r, 1.0, -1)
    color[(alpha > 0) & (shade == 0)] *= 0.55
    cv2.circle(color, (c - r // 3, c - r // 3), max(1, r // 4),
               (255, 255, 255), -1)
    return _shrink(alpha, color, side)


def _boat(rng: np.random.Generator, length: float) -> Sprite:
    alpha, color, side = _canvas(length)
    s, c = _SUPERSAMPLE, side * _SUPERSAMPLE / 2
    half_l, half_w = length * s / 2, length * s / 2 / rng.uniform(2.6, 3.6)
    hull = np.array([[-half_l, -half_w], [0.55 * half_l, -half_w],
                     [half_l, 0], [0.55 * half_l, half_w],
                     [-half_l, half_w]], np.float32)
    a = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]],
                   np.float32)

    def place(points):
        return (points @ rot.T + c).round().astype(np.int32)

    paint = [(235, 235, 235), (200, 200, 205), (60, 60, 200),
             (160, 90, 40)][rng.integers(4)]
    cv2.fillPoly(alpha, [place(hull)], 1.0)
    cv2.fillPoly(color, [place(hull)], paint)
    cabin = np.array([[-0.5, -0.55], [0.1, -0.55], [0.1, 0.55],
                      [-0.5, 0.55]], np.float32) * [half_l, half_w]
    cv2.fillPoly(color, [place(cabin)], (70, 70, 80))
    return _shrink(alpha, color, side)


def _streak(rng: np.random.Generator, length: float) -> Sprite:
    """A white cap: an elongated white streak, the boat's look-alike."""
    alpha, color, side = _canvas(length)
    s, c = _SUPERSAMPLE, int(side * _SUPERSAMPLE / 2)
    axes = (int(length * s / 2), max(1, int(length * s / rng.uniform(6, 10))))
    cv2.ellipse(alpha, (c, c), axes, rng.uniform(0, 180), 0, 360,
                rng.uniform(0.5, 0.9), -1)
    color[:] = (240, 245, 245)
    return _shrink(alpha, color, side)


def _debris(rng: np.random.Generator, size: float) -> Sprite:
    """Floating debris or a rock: a dull blob, the swimmer's look-alike."""
    alpha, color, side = _canvas(size)
    s, c = _SUPERSAMPLE, int(side * _SUPERSAMPLE / 2)
    axes = (int(size * s / 2), int(size * s / rng.uniform(2, 3.5)))
    cv2.ellipse(alpha, (c, c), axes, rng.uniform(0, 180), 0, 360, 1.0, -1)
    color[:] = np.array([rng.uniform(40, 110)] * 3) + rng.uniform(-15, 15, 3)
    return _shrink(alpha, color, side)


_OBJECTS: Dict[str, Tuple[Callable, Callable]] = {
    # class: (sprite, size sampler)
    'swimmer': (_swimmer, lambda rng: rng.uniform(4, 12)),
    'boat': (_boat, lambda rng: rng.uniform(12, 36) if rng.random() < 0.75
             else rng.uniform(36, 80)),
    'buoy': (_buoy, lambda rng: rng.uniform(5, 12)),
}
_CLASS_P = (0.45, 0.3, 0.25)


def _paste(image: np.ndarray, sprite: Sprite, cx: float, cy: float
           ) -> Optional[List[float]]:
    """Blend a sprite centred at ``(cx, cy)``; its xyxy box (pixel
    corners) where ``alpha >= 0.3``, or None when it falls off the frame."""
    alpha, color = sprite
    side = alpha.shape[0]
    x0, y0 = int(round(cx - side / 2)), int(round(cy - side / 2))
    h, w = image.shape[:2]
    if x0 < 0 or y0 < 0 or x0 + side > w or y0 + side > h:
        return None
    region = image[y0:y0 + side, x0:x0 + side]
    region[:] = region * (1 - alpha[..., None]) + color * alpha[..., None]
    rows, cols = np.nonzero(alpha >= _ALPHA_IN_BOX)
    if rows.size == 0:
        return None
    return [float(x0 + cols.min()), float(y0 + rows.min()),
            float(x0 + cols.max() + 1), float(y0 + rows.max() + 1)]


def _overlaps(box: List[float], boxes: List[List[float]], margin: float
              ) -> bool:
    for b in boxes:
        if (box[0] < b[2] + margin and b[0] < box[2] + margin
                and box[1] < b[3] + margin and b[1] < box[3] + margin):
            return True
    return False


def render_frame(spec: SyntheticDroneSpec, seed: int, split: str,
                 index: int) -> Tuple[np.ndarray, List[List[float]],
                                      List[int]]:
    """One frame: ``(BGR uint8 (H, W, 3), xyxy boxes, class indices)``."""
    rng = np.random.default_rng([seed, SPLITS.index(split), index])
    h, w = spec.height, spec.width
    land = _shore_mask(rng, h, w)[..., None]
    image = _water(rng, h, w)
    if land.any():
        image = (1 - land) * image + land * _land(rng, h, w)
    water = land[..., 0] < 0.05

    def on_water(x: float, y: float) -> bool:
        return 0 <= x < w and 0 <= y < h and bool(water[int(y), int(x)])

    # distractors first: objects are drawn over them, never hidden
    num_distractors = rng.poisson(spec.distractors * h * w / 1e6)
    for _ in range(num_distractors):
        x, y = rng.uniform(0, w), rng.uniform(0, h)
        if on_water(x, y):
            sprite = (_streak(rng, rng.uniform(6, 30)) if rng.random() < 0.6
                      else _debris(rng, rng.uniform(3, 10)))
        else:
            sprite = _debris(rng, rng.uniform(4, 16))
        _paste(image, sprite, x, y)

    boxes: List[List[float]] = []
    labels: List[int] = []

    def place(x: float, y: float) -> None:
        if not on_water(x, y):
            return
        label = int(rng.choice(len(CLASSES), p=_CLASS_P))
        draw, size = _OBJECTS[CLASSES[label]]
        sprite = draw(rng, size(rng))
        side = sprite[0].shape[0]
        probe = [x - side / 2, y - side / 2, x + side / 2, y + side / 2]
        if _overlaps(probe, boxes, margin=1.0):
            return
        box = _paste(image, sprite, x, y)
        if box is not None:
            boxes.append(box)
            labels.append(label)

    for _ in range(rng.integers(spec.clusters[0], spec.clusters[1] + 1)):
        for _ in range(20):  # a centre on open water
            cx, cy = rng.uniform(0.1 * w, 0.9 * w), rng.uniform(0.1 * h,
                                                                0.9 * h)
            if on_water(cx, cy):
                break
        spread = rng.uniform(0.02, 0.06) * w
        count = rng.integers(spec.cluster_size[0], spec.cluster_size[1] + 1)
        for _ in range(count):
            place(cx + rng.normal(0, spread), cy + rng.normal(0, spread))
    for _ in range(rng.integers(spec.isolated[0], spec.isolated[1] + 1)):
        place(rng.uniform(0, w), rng.uniform(0, h))

    # camera: a little sensor noise
    image += 2.0 * rng.standard_normal(image.shape, dtype=np.float32)
    return np.clip(image, 0, 255).astype(np.uint8), boxes, labels


def _coco(spec: SyntheticDroneSpec,
          frames: List[Tuple[str, List[List[float]], List[int]]]) -> dict:
    images, annotations = [], []
    for image_id, (file_name, boxes, labels) in enumerate(frames, 1):
        images.append(dict(id=image_id, file_name=file_name,
                           width=spec.width, height=spec.height))
        for (x1, y1, x2, y2), label in zip(boxes, labels):
            w, h = x2 - x1, y2 - y1
            annotations.append(dict(
                id=len(annotations) + 1, image_id=image_id,
                category_id=label + 1, bbox=[x1, y1, w, h], area=w * h,
                iscrowd=0))
    return dict(images=images, annotations=annotations,
                categories=[dict(id=i + 1, name=n)
                            for i, n in enumerate(CLASSES)])


def _manifest(spec: SyntheticDroneSpec, seed: int) -> dict:
    return dict(generator_version=GENERATOR_VERSION, seed=seed,
                spec=asdict(spec), classes=list(CLASSES))


def is_cached(out_dir: str, spec: SyntheticDroneSpec, seed: int) -> bool:
    """Whether ``out_dir`` holds this exact dataset: its manifest, and the
    annotations and every image of each of :data:`SPLITS` in place."""
    path = osp.join(out_dir, 'manifest.json')
    if not osp.isfile(path):
        return False
    with open(path) as f:
        manifest = json.load(f)
    # through json, as stored: tuples become lists
    expected = json.loads(json.dumps(_manifest(spec, seed)))
    if {k: manifest.get(k) for k in expected} != expected:
        return False
    for split in SPLITS:
        ann = osp.join(out_dir, 'annotations', f'{split}.json')
        if not osp.isfile(ann):
            return False
        with open(ann) as f:
            names = [i['file_name'] for i in json.load(f)['images']]
        if not all(osp.isfile(osp.join(out_dir, split, n)) for n in names):
            return False
    return True


def _show_progress(split: str, done: int, total: int, start: float) -> None:
    """A bar redrawn in place on a terminal; a line per tenth in a log."""
    tty = sys.stdout.isatty()
    if not tty and done % max(1, total // 10) and done != total:
        return
    filled = int(30 * done / total)
    print(f'{chr(13) if tty else ""}  {split:5s} [{"#" * filled}'
          f'{"." * (30 - filled)}] {done}/{total} frames, '
          f'{time.time() - start:5.1f} s',
          end='\n' if not tty or done == total else '', flush=True)


def _write_frame(job: Tuple[SyntheticDroneSpec, int, str, int, str, int]
                 ) -> Tuple[str, List[List[float]], List[int]]:
    spec, seed, split, index, out_dir, quality = job
    image, boxes, labels = render_frame(spec, seed, split, index)
    name = f'{index:06d}.jpg'
    cv2.imwrite(osp.join(out_dir, split, name), image,
                [cv2.IMWRITE_JPEG_QUALITY, quality])
    return name, boxes, labels


def make_synthetic_drone(out_dir: str, seed: int = 0,
                         spec: SyntheticDroneSpec = SyntheticDroneSpec(),
                         progress: bool = True, jpeg_quality: int = 95,
                         workers: Optional[int] = None) -> dict:
    """Generate (or find cached) the dataset under ``out_dir``.

    Args:
        out_dir: where the dataset goes.
        seed: the dataset's seed; frames depend on it and their index only.
        spec: sizes and densities.
        progress: print a progress bar and a summary.
        jpeg_quality: of the written frames.
        workers: processes drawing frames (default: the CPU count, at most
            4); the frames do not depend on it.

    Returns:
        the manifest, with per-split frame and object counts.
    """
    if is_cached(out_dir, spec, seed):
        with open(osp.join(out_dir, 'manifest.json')) as f:
            manifest = json.load(f)
        if progress:
            print(f'synthetic drone data: cached in {out_dir} '
                  f"({manifest['counts']})", flush=True)
        return manifest
    manifest = _manifest(spec, seed)
    counts = {}
    start = time.time()
    os.makedirs(osp.join(out_dir, 'annotations'), exist_ok=True)
    workers = workers or min(os.cpu_count() or 1, 4)
    pool = multiprocessing.get_context('spawn').Pool(workers) \
        if workers > 1 else None
    try:
        for split in SPLITS:
            num = spec.frames(split)
            os.makedirs(osp.join(out_dir, split), exist_ok=True)
            jobs = [(spec, seed, split, i, out_dir, jpeg_quality)
                    for i in range(num)]
            frames = []
            for index, frame in enumerate(
                    pool.imap(_write_frame, jobs) if pool else
                    map(_write_frame, jobs)):
                frames.append(frame)
                if progress:
                    _show_progress(split, index + 1, num, start)
            coco = _coco(spec, frames)
            with open(osp.join(out_dir, 'annotations', f'{split}.json'),
                      'w') as f:
                json.dump(coco, f)
            counts[split] = dict(frames=num,
                                 objects=len(coco['annotations']))
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    manifest['counts'] = counts
    # written last: an interrupted run is never mistaken for a cached one
    with open(osp.join(out_dir, 'manifest.json'), 'w') as f:
        json.dump(manifest, f, indent=2)
    if progress:
        print(f'synthetic drone data: {counts} in {out_dir}, '
              f'{time.time() - start:.1f} s', flush=True)
    return manifest
