"""Convert VisDrone2019-DET annotations to a COCO json.

Native layout (one annotation file per image)::

    SRC/images/0000001_00000_d_0000001.jpg
    SRC/annotations/0000001_00000_d_0000001.txt

Each annotation line is ``bbox_left,bbox_top,bbox_width,bbox_height,score,
object_category,truncation,occlusion``: integers, absolute pixels, a
trailing comma allowed, blank lines skipped. Categories 1..10 (pedestrian ...
motor) become COCO categories 1..10 with the same names; ``file_name`` is
relative to ``SRC/images``; truncation and occlusion are kept as annotation
attributes. Boxes of zero width or height are kept and counted (mmdet's
``CocoDataset`` skips boxes under 1 px when it loads them).

Ignored regions
---------------
Category 0 ("ignored regions"), category 11 ("others") and boxes with
``score == 0`` (the VisDrone format's "ignored in evaluation" flag) are
ignored regions. Each is written once per class, as an ``iscrowd=1``
annotation of that class, with no ``ignore`` key:

* mmdet 3.3 ``CocoDataset.parse_data_info`` drops an annotation whose
  ``ignore`` key is true or whose ``category_id`` is not one of the dataset's
  classes, and loads ``iscrowd=1`` as an instance with ``ignore_flag=1``;
  ``PackDetInputs`` moves those to ``ignored_instances``, so they are never
  training targets.
* ``CocoMetric`` evaluates with pycocotools' ``COCOeval``, which treats crowd
  ground truth as ignored (``gt['ignore'] = gt['iscrowd']``), never counts it
  as a missed object, and marks a detection that overlaps it (intersection
  over the detection's area) as ignored instead of a false positive. Ground
  truth is matched per category, so only a crowd copy of every class makes
  the region neutral for detections of any class.

A separate "ignored" category would be dropped by the dataset and leave
detections inside the region counted as false positives.

Usage::

    python tools/dataset_converters/visdrone2coco.py \\
        --src data/VisDrone2019-DET-train \\
        --out data/VisDrone2019-DET-train/train_coco.json
"""
import argparse
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

from zoomdet_mm.datasets.converters import (AnnotationFormatError,
                                            ConversionSummary, coco_dict,
                                            converter_parser,
                                            crowd_annotations, image_size,
                                            ignored_region_line, int_fields,
                                            progress,
                                            run_converter, zero_size_line)

CLASSES = ('pedestrian', 'people', 'bicycle', 'car', 'van', 'truck',
           'tricycle', 'awning-tricycle', 'bus', 'motor')
# Native ids of the classes, also their COCO category ids.
OBJECT_CATEGORIES = range(1, len(CLASSES) + 1)
# Native categories that are ignored regions, with their native names.
IGNORED_CATEGORIES = {0: 'ignored regions', 11: 'others'}
NUM_FIELDS = 8


class VisDroneBox(NamedTuple):
    """One line of a VisDrone-DET annotation file."""
    left: int
    top: int
    width: int
    height: int
    score: int
    category: int
    truncation: int
    occlusion: int

    @property
    def ignore_reason(self) -> Optional[str]:
        """Why this box is an ignored region, or None for an object."""
        if self.category in IGNORED_CATEGORIES:
            name = IGNORED_CATEGORIES[self.category]
            return f'category {self.category} ({name})'
        if self.score == 0:
            return 'score 0'
        return None


@dataclass
class VisDroneSummary(ConversionSummary):
    """What a conversion wrote, for the printed report."""
    ignored_regions: Counter = field(default_factory=Counter)
    zero_size_boxes: int = 0

    def report(self) -> str:
        """A human-readable multi-line summary."""
        lines = [f'images: {self.num_images}', *self.box_lines(CLASSES),
                 ignored_region_line(sum(self.ignored_regions.values()))]
        lines += [f'  {reason}: {count}'
                  for reason, count in sorted(self.ignored_regions.items())]
        lines.append(zero_size_line(self.zero_size_boxes))
        return '\n'.join(lines)


def parse_line(text: str, path: Path, line_no: int) -> Optional[VisDroneBox]:
    """Parse one annotation line; None for a blank line.

    Raises:
        AnnotationFormatError: wrong field count, a non-integer field, a
            negative width or height, an unknown category or a score other
            than 0 or 1.
    """
    text = text.strip()
    values = int_fields(text, path, line_no, NUM_FIELDS)
    if values is None:
        return None
    box = VisDroneBox(*values)
    if box.width < 0 or box.height < 0:
        raise AnnotationFormatError(
            path, f'negative width or height: {text!r}', line_no)
    if (box.category not in OBJECT_CATEGORIES
            and box.category not in IGNORED_CATEGORIES):
        raise AnnotationFormatError(
            path, f'unknown object_category {box.category}: {text!r}',
            line_no)
    if box.score not in (0, 1):
        raise AnnotationFormatError(
            path, 'ground-truth score must be 0 or 1, got '
            f'{box.score}: {text!r}', line_no)
    return box


def read_annotation_file(path: Path) -> List[VisDroneBox]:
    """All boxes of one annotation file, in file order."""
    with path.open() as f:
        boxes = (parse_line(text, path, line_no)
                 for line_no, text in enumerate(f, start=1))
        return [box for box in boxes if box is not None]


def pair_images_with_annotations(src: Path) -> List[Tuple[Path, Path]]:
    """``(image, annotation file)`` pairs of ``src``, sorted by name.

    Raises:
        FileNotFoundError: a folder is missing or empty, or an image and its
            annotation file do not both exist.
    """
    image_dir, ann_dir = src / 'images', src / 'annotations'
    for folder in (image_dir, ann_dir):
        if not folder.is_dir():
            raise FileNotFoundError(f'no folder {folder}')
    images = {path.stem: path for path in image_dir.glob('*.jpg')}
    annotations = {path.stem: path for path in ann_dir.glob('*.txt')}
    if not annotations:
        raise FileNotFoundError(f'no annotation files (*.txt) in {ann_dir}')
    without_image = sorted(set(annotations) - set(images))
    if without_image:
        raise FileNotFoundError(
            f'{len(without_image)} annotation file(s) have no image in '
            f'{image_dir}, e.g. {annotations[without_image[0]]}')
    without_annotation = sorted(set(images) - set(annotations))
    if without_annotation:
        raise FileNotFoundError(
            f'{len(without_annotation)} image(s) have no annotation file in '
            f'{ann_dir}, e.g. {images[without_annotation[0]]}')
    return [(images[stem], annotations[stem]) for stem in sorted(images)]


def convert_visdrone(src: Path) -> Tuple[Dict, VisDroneSummary]:
    """Build the COCO dict of a VisDrone-DET split folder.

    Args:
        src: the folder holding ``images/`` and ``annotations/``.

    Returns:
        The COCO dict and a summary of what it holds.

    Raises:
        FileNotFoundError: see ``pair_images_with_annotations``.
        AnnotationFormatError: a malformed annotation line.
    """
    pairs = pair_images_with_annotations(src)
    summary = VisDroneSummary(num_images=len(pairs))
    images, annotations = [], []
    for image_id, (image_path, ann_path) in enumerate(
            progress(pairs, desc='VisDrone', unit='img'), start=1):
        width, height = image_size(image_path)
        images.append(dict(id=image_id, file_name=image_path.name,
                           width=width, height=height))
        for box in read_annotation_file(ann_path):
            bbox = [box.left, box.top, box.width, box.height]
            area = box.width * box.height
            if area == 0:
                summary.zero_size_boxes += 1
            reason = box.ignore_reason
            if reason is not None:
                summary.ignored_regions[reason] += 1
                annotations += crowd_annotations(image_id, bbox, area,
                                                 OBJECT_CATEGORIES)
                continue
            summary.boxes_per_class[CLASSES[box.category - 1]] += 1
            annotations.append(
                dict(image_id=image_id, category_id=box.category, bbox=bbox,
                     area=area, iscrowd=0, truncation=box.truncation,
                     occlusion=box.occlusion))
    return coco_dict(f'VisDrone2019-DET {src.name}', images, annotations,
                     CLASSES), summary


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    """The command-line arguments."""
    parser = converter_parser(
        'Convert VisDrone2019-DET annotations to a COCO json.',
        src_help='split folder with images/ and annotations/')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Convert, write the json and print the summary; exit 1 on bad input."""
    args = parse_args(argv)
    run_converter(lambda: convert_visdrone(args.src), args.out)


if __name__ == '__main__':
    main()
