"""What the dataset converters share: their error, summary, progress, the
COCO dict they write and their command line.

The converters (``tools/dataset_converters/{visdrone,uavdt,dior}2coco.py``)
each read one native annotation format; everything after the reading is
here, so that their jsons, reports and exits agree:

* ``AnnotationFormatError``: a native annotation that cannot be converted,
  naming its file (and line); ``int_fields`` reads a line of integers;
* ``ConversionSummary``: the counts every converter reports (images, boxes
  per class), subclassed for each dataset's own counts;
* ``progress`` and ``image_size``: the per-image loop;
* ``crowd_annotations``, ``coco_dict``: ignored regions as one ``iscrowd=1``
  box per class, and the json's layout (categories ``1..len(classes)``,
  annotation ids ``1..N`` in order);
* ``converter_parser`` and ``run_converter``: ``--src`` / ``--out``, and the
  ``main`` that writes the json and the report, or exits with ``error: ...``
  (status 1) on bad input.

Box coordinates are COCO's: ``[x, y, width, height]`` in absolute pixels.
"""
import argparse
import json
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import (Callable, Dict, Iterable, List, Optional, Sequence,
                    Tuple, TypeVar)

from PIL import Image
from tqdm import tqdm

Item = TypeVar('Item')


class AnnotationFormatError(ValueError):
    """A native annotation that cannot be converted as it is.

    Args:
        path: the annotation file.
        reason: what is wrong (and, where there is one, the fix).
        line_no: the 1-based line of a line-based format, else None.
    """

    def __init__(self, path: Path, reason: str,
                 line_no: Optional[int] = None) -> None:
        where = str(path) if line_no is None else f'{path}:{line_no}'
        super().__init__(f'{where}: {reason}')


def int_fields(text: str, path: Path, line_no: int,
               num_fields: int) -> Optional[List[int]]:
    """The integers of one comma-separated annotation line (a trailing
    comma allowed); None for a blank line.

    Raises:
        AnnotationFormatError: not ``num_fields`` fields, or one that is not
            an integer.
    """
    text = text.strip()
    if not text:
        return None
    fields = text.split(',')
    if fields[-1] == '':
        fields.pop()
    if len(fields) != num_fields:
        raise AnnotationFormatError(
            path, f'expected {num_fields} comma-separated fields, got '
            f'{len(fields)}: {text!r}', line_no)
    try:
        return [int(value) for value in fields]
    except ValueError:
        raise AnnotationFormatError(path, f'non-integer field: {text!r}',
                                    line_no) from None


@dataclass
class ConversionSummary:
    """The counts every conversion reports; each converter subclasses it
    with its own counts and ``report``."""
    num_images: int = 0
    boxes_per_class: Counter = field(default_factory=Counter)

    def box_lines(self, classes: Sequence[str]) -> List[str]:
        """``boxes: N`` and one indented line per class, in ``classes``'
        order (zero counts included)."""
        lines = [f'boxes: {sum(self.boxes_per_class.values())}']
        lines += [f'  {name}: {self.boxes_per_class[name]}'
                  for name in classes]
        return lines

    def report(self) -> str:
        """A human-readable multi-line summary."""
        raise NotImplementedError


def ignored_region_line(count: int) -> str:
    """The report line of ``count`` ignored regions (``crowd_annotations``
    writes each once per class)."""
    return (f'ignored regions: {count} (one iscrowd annotation per class '
            'each)')


def zero_size_line(count: int) -> str:
    """The report line of boxes of zero width or height (kept: mmdet's
    ``CocoDataset`` skips boxes under 1 px when it loads them)."""
    return f'zero-width or zero-height boxes (kept): {count}'


def progress(items: Sequence[Item], desc: str, unit: str) -> Iterable[Item]:
    """``items`` with a progress bar on stderr."""
    return tqdm(items, desc=desc, unit=unit)


def image_size(path: Path) -> Tuple[int, int]:
    """``(width, height)`` of an image file, read from its header."""
    with Image.open(path) as image:
        return image.size


def crowd_annotations(image_id: int, bbox: Sequence[int], area: int,
                      category_ids: Iterable[int]) -> List[Dict]:
    """An ignored region as one ``iscrowd=1`` annotation (without id) of
    each class in ``category_ids``.

    mmdet loads ``iscrowd=1`` as an ``ignore_flag=1`` instance (never a
    training target), and COCOeval matches ground truth per category, so
    only a crowd copy of every class makes the region neutral for
    detections of any class.
    """
    return [dict(image_id=image_id, category_id=category_id,
                 bbox=list(bbox), area=area, iscrowd=1)
            for category_id in category_ids]


def coco_categories(classes: Sequence[str]) -> List[Dict]:
    """COCO ``categories``: ids ``1..len(classes)`` in ``classes``' order."""
    return [dict(id=i, name=name) for i, name in enumerate(classes, start=1)]


def coco_dict(description: str, images: List[Dict],
              annotations: List[Dict], classes: Sequence[str]) -> Dict:
    """The COCO json's dict; numbers ``annotations`` ``1..N`` in order (in
    place: each gets an ``id``)."""
    for ann_id, annotation in enumerate(annotations, start=1):
        annotation['id'] = ann_id
    return dict(info=dict(description=description), licenses=[],
                images=images, annotations=annotations,
                categories=coco_categories(classes))


def converter_parser(description: str,
                     src_help: str) -> argparse.ArgumentParser:
    """A parser with the converters' ``--src`` (a folder) and ``--out``
    (the json to write); each converter adds its own options."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument('--src', type=Path, required=True, help=src_help)
    parser.add_argument('--out', type=Path, required=True,
                        help='the COCO json to write')
    return parser


def run_converter(convert: Callable[[], Tuple[Dict, ConversionSummary]],
                  out: Path) -> None:
    """A converter's ``main`` after parsing: convert, write the json to
    ``out`` (its folder made), print the summary.

    Raises:
        SystemExit: ``error: <message>`` (status 1) for an
            ``AnnotationFormatError`` or a missing file; nothing is written.
    """
    try:
        coco, summary = convert()
    except (AnnotationFormatError, FileNotFoundError) as error:
        sys.exit(f'error: {error}')
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open('w') as f:
        json.dump(coco, f)
    print(summary.report())
    print(f'wrote {out}')
