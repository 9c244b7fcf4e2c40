"""Convert DIOR's VOC-style XML annotations (horizontal boxes) to a COCO json.

Native layout (the release, its zips unzipped into SRC)::

    SRC/JPEGImages-trainval/00001.jpg ... 11725.jpg
    SRC/JPEGImages-test/11726.jpg ... 23463.jpg
    SRC/Annotations/Horizontal Bounding Boxes/00001.xml ...  (current
        release, beside "Oriented Bounding Boxes/" of DIOR-R)
      or SRC/Annotations/00001.xml ...                        (first release)
    SRC/ImageSets/Main/train.txt  val.txt  test.txt   (one image id a line)

Variants found in copies of it are read as well: image folders one level
deeper or with a suffix, as some unzip tools leave them
(``JPEGImages-trainval/JPEGImages-trainval/``,
``JPEGImages-trainval-002/JPEGImages-trainval/``; every ``JPEGImages*``
folder of SRC and the ``JPEGImages*`` folders inside them are searched),
split lists in ``ImageSets/`` instead of ``ImageSets/Main/``, ids listed
with their ``.jpg``, and ``--ann-dir`` for an XML folder elsewhere.

Splits: ``train``, ``val``, ``test`` and ``trainval`` (``trainval.txt`` if
the release has it, else ``train.txt`` then ``val.txt``): the paper trains
on trainval and evaluates on test.

Each ``<object>`` gives ``<name>`` and ``<bndbox>`` with ``xmin ymin xmax
ymax``, read as the box's edges in pixels (``bbox = [xmin, ymin, xmax -
xmin, ymax - ymin]``, the convention of the DIOR COCO jsons in use), and
an optional ``<difficult>``; a difficult object is written as an
``iscrowd=1`` box (ignored by training and by COCO evaluation, as VOC
ignores it). Class names are matched whatever their case and punctuation
(``Expressway-Service-area`` is ``expressway-service-area``); categories
1..20 follow DIOR's order (``CLASSES``). ``file_name`` is relative to SRC
(``JPEGImages-trainval/00001.jpg``); width and height are the image's (an
XML ``<size>`` that disagrees is counted). Boxes reaching outside the image
are clipped to it and counted.

Errors name the file and the fix: a missing split list, XML or image, an
XML that does not parse or lacks a field, an unknown class (correct it or
map it with ``--class-alias NAME=CLASS``) and a box with no area inside its
image (correct it, or leave such boxes out, counted, with
``--skip-degenerate``).

Usage::

    python tools/dataset_converters/dior2coco.py --src data/DIOR \\
        --split trainval --out data/DIOR/annotations/trainval.json
"""
import argparse
import re
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from zoomdet_mm.datasets.converters import (AnnotationFormatError,
                                            ConversionSummary, coco_dict,
                                            converter_parser, image_size,
                                            progress, run_converter)

CLASSES = ('airplane', 'airport', 'baseballfield', 'basketballcourt',
           'bridge', 'chimney', 'dam', 'expressway-service-area',
           'expressway-toll-station', 'golffield', 'groundtrackfield',
           'harbor', 'overpass', 'ship', 'stadium', 'storagetank',
           'tenniscourt', 'trainstation', 'vehicle', 'windmill')
SPLITS = ('train', 'val', 'trainval', 'test')
#: Where the horizontal-box XMLs are, relative to SRC, in search order.
ANNOTATION_DIRS = ('Annotations/Horizontal Bounding Boxes', 'Annotations')
#: Where the split lists are, relative to SRC, in search order.
SPLIT_DIRS = ('ImageSets/Main', 'ImageSets')
BOX_FIELDS = ('xmin', 'ymin', 'xmax', 'ymax')


def class_key(name: str) -> str:
    """A class name without case or punctuation: the key names match on."""
    return re.sub(r'[^a-z0-9]', '', name.lower())


CLASS_OF_KEY = {class_key(name): name for name in CLASSES}


@dataclass
class DIORSummary(ConversionSummary):
    """What a conversion wrote, for the printed report."""
    split: str = ''
    difficult_boxes: int = 0
    clipped_boxes: int = 0
    skipped_degenerate_boxes: int = 0
    size_mismatches: int = 0
    aliased: Counter = field(default_factory=Counter)

    def report(self) -> str:
        """A human-readable multi-line summary."""
        lines = [f'split: {self.split}', f'images: {self.num_images}',
                 *self.box_lines(CLASSES),
                 'difficult boxes (written as iscrowd=1): '
                 f'{self.difficult_boxes}',
                 f'boxes clipped to their image: {self.clipped_boxes}',
                 'degenerate boxes left out (--skip-degenerate): '
                 f'{self.skipped_degenerate_boxes}',
                 'XML <size> differing from the image (the image size is '
                 f'used): {self.size_mismatches}']
        lines += [f'class alias {alias}: {count} box(es)'
                  for alias, count in sorted(self.aliased.items())]
        return '\n'.join(lines)


def read_split(src: Path, split: str) -> List[str]:
    """The image ids of a split, in list order, without duplicates.

    Raises:
        FileNotFoundError: no list for the split.
    """
    if split == 'trainval' and find_split_file(src, 'trainval') is None:
        return list(dict.fromkeys(read_split(src, 'train')
                                  + read_split(src, 'val')))
    path = find_split_file(src, split)
    if path is None:
        looked = ', '.join(str(src / d / f'{split}.txt') for d in SPLIT_DIRS)
        raise FileNotFoundError(
            f'no split list {split}.txt (looked for {looked}): unzip '
            "DIOR's ImageSets.zip into the DIOR folder")
    ids = []
    for line in path.read_text().splitlines():
        image_id = line.strip()
        if image_id:
            ids.append(image_id[:-4] if image_id.lower().endswith('.jpg')
                       else image_id)
    return list(dict.fromkeys(ids))


def find_split_file(src: Path, split: str) -> Optional[Path]:
    for folder in SPLIT_DIRS:
        path = src / folder / f'{split}.txt'
        if path.is_file():
            return path
    return None


def find_annotation_dir(src: Path, ann_dir: Optional[Path] = None) -> Path:
    """The folder of horizontal-box XMLs.

    Raises:
        FileNotFoundError: none holds any ``*.xml``.
    """
    candidates = [ann_dir] if ann_dir is not None else [
        src / folder for folder in ANNOTATION_DIRS]
    for folder in candidates:
        if folder.is_dir() and next(folder.glob('*.xml'), None) is not None:
            return folder
    looked = ', '.join(str(folder) for folder in candidates)
    oriented = src / 'Annotations' / 'Oriented Bounding Boxes'
    hint = (f' ({oriented} holds oriented boxes, which this converter does '
            'not read)' if oriented.is_dir() and ann_dir is None else '')
    raise FileNotFoundError(
        f'no horizontal-box XMLs (*.xml) in {looked}{hint}: unzip DIOR\'s '
        'Annotations.zip into the DIOR folder, or give their folder with '
        '--ann-dir')


def index_images(src: Path) -> Tuple[Dict[str, Path], List[Path]]:
    """``{image id: path}`` of every ``*.jpg`` in the ``JPEGImages*``
    folders of SRC and the ``JPEGImages*`` folders inside them (the first
    folder, in sorted order, wins for an id found twice), and the folders
    searched."""
    folders = []
    for folder in sorted(src.glob('JPEGImages*')):
        if folder.is_dir():
            folders.append(folder)
            folders += sorted(sub for sub in folder.glob('JPEGImages*')
                              if sub.is_dir())
    images: Dict[str, Path] = {}
    for folder in folders:
        for path in sorted(folder.iterdir()):
            if path.suffix.lower() == '.jpg':
                images.setdefault(path.stem, path)
    return images, folders


def _text(element: ET.Element, tag: str, path: Path, what: str) -> str:
    child = element.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise AnnotationFormatError(
            path, f'{what} has no <{tag}>: correct the XML, or re-extract '
            "it from DIOR's Annotations.zip")
    return child.text.strip()


def _number(text: str, path: Path, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise AnnotationFormatError(
            path, f'{what} is not a number: {text!r}; correct the '
            'XML') from None


def _plain(value: float):
    """An integral float as an int (DIOR's coordinates are integers)."""
    return int(value) if float(value).is_integer() else value


def parse_xml(path: Path, width: int, height: int,
              aliases: Mapping[str, str], skip_degenerate: bool,
              summary: DIORSummary) -> List[Dict]:
    """The COCO annotations (without ids) of one XML, for an image of
    ``width`` x ``height``.

    Raises:
        AnnotationFormatError: the XML does not parse, lacks a field, has
            an unknown class or (without ``skip_degenerate``) a box with no
            area inside the image.
    """
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise AnnotationFormatError(
            path, f'not valid XML ({error}): re-extract it from DIOR\'s '
            'Annotations.zip') from None
    if root.tag != 'annotation':
        raise AnnotationFormatError(
            path, f'root element is <{root.tag}>, not <annotation>: not a '
            'DIOR (VOC) annotation')
    size = root.find('size')
    if size is not None:
        try:
            xml_size = (float(size.findtext('width', '')),
                        float(size.findtext('height', '')))
        except ValueError:
            xml_size = None
        if xml_size != (width, height):
            summary.size_mismatches += 1
    annotations = []
    for index, obj in enumerate(root.findall('object'), start=1):
        name = _text(obj, 'name', path, f'object {index}')
        what = f'object {index} ({name})'
        key = class_key(name)
        if key in CLASS_OF_KEY:
            category = CLASS_OF_KEY[key]
        elif name in aliases:
            category = aliases[name]
            summary.aliased[f'{name}={category}'] += 1
        else:
            raise AnnotationFormatError(
                path, f"{what}: unknown class {name!r}, not one of DIOR's "
                f"20 ({', '.join(CLASSES)}): correct its <name>, or map it "
                f"with --class-alias '{name}=<class>'")
        bndbox = obj.find('bndbox')
        if bndbox is None:
            raise AnnotationFormatError(
                path, f'{what} has no <bndbox>: correct the XML, or '
                "re-extract it from DIOR's Annotations.zip (the horizontal "
                'boxes)')
        x1, y1, x2, y2 = (_number(_text(bndbox, tag, path, what), path,
                                  f'{what} <{tag}>') for tag in BOX_FIELDS)
        box = (min(max(x1, 0.0), width), min(max(y1, 0.0), height),
               min(max(x2, 0.0), width), min(max(y2, 0.0), height))
        if box[2] <= box[0] or box[3] <= box[1]:
            if skip_degenerate:
                summary.skipped_degenerate_boxes += 1
                continue
            raise AnnotationFormatError(
                path, f'{what}: degenerate box xmin={_plain(x1)} '
                f'ymin={_plain(y1)} xmax={_plain(x2)} ymax={_plain(y2)}, '
                f'with no area inside the {width}x{height} image: correct '
                'or delete this <object>, or pass --skip-degenerate to '
                'leave such boxes out (counted)')
        if box != (x1, y1, x2, y2):
            summary.clipped_boxes += 1
        difficult = obj.findtext('difficult', '0').strip() == '1'
        summary.difficult_boxes += difficult
        summary.boxes_per_class[category] += 1
        w, h = box[2] - box[0], box[3] - box[1]
        annotations.append(dict(
            category_id=CLASSES.index(category) + 1,
            bbox=[_plain(box[0]), _plain(box[1]), _plain(w), _plain(h)],
            area=_plain(w * h), iscrowd=int(difficult)))
    return annotations


def convert_dior(src: Path, split: str, ann_dir: Optional[Path] = None,
                 aliases: Optional[Mapping[str, str]] = None,
                 skip_degenerate: bool = False
                 ) -> Tuple[Dict, DIORSummary]:
    """Build the COCO dict of one DIOR split.

    Args:
        src: the DIOR folder (``JPEGImages-*``, ``Annotations``,
            ``ImageSets``).
        split: one of ``SPLITS``.
        ann_dir: the XML folder, if not one of ``ANNOTATION_DIRS``.
        aliases: ``{name in the XMLs: one of CLASSES}`` for names that are
            not DIOR's.
        skip_degenerate: leave boxes with no area inside their image out
            (counted) instead of failing.

    Returns:
        The COCO dict and a summary of what it holds.

    Raises:
        FileNotFoundError: a split list, XML or image is missing.
        AnnotationFormatError: an XML cannot be converted.
    """
    aliases = dict(aliases or {})
    for name, target in aliases.items():
        if target not in CLASSES:
            raise ValueError(f'--class-alias {name}={target}: {target!r} is '
                             f"not one of DIOR's classes {CLASSES}")
    if not src.is_dir():
        raise FileNotFoundError(f'no DIOR folder {src}')
    image_ids = read_split(src, split)
    xml_dir = find_annotation_dir(src, ann_dir)
    images_by_id, image_folders = index_images(src)
    summary = DIORSummary(split=split, num_images=len(image_ids))
    images, annotations = [], []
    for coco_id, image_id in enumerate(
            progress(image_ids, desc=f'DIOR {split}', unit='img'), start=1):
        xml_path = xml_dir / f'{image_id}.xml'
        if not xml_path.is_file():
            raise FileNotFoundError(
                f'no annotation {xml_path} for image {image_id} of the '
                f'{split} split: unzip DIOR\'s Annotations.zip into {src}, '
                'or give the XML folder with --ann-dir')
        image_path = images_by_id.get(image_id)
        if image_path is None:
            searched = ', '.join(str(f) for f in image_folders) or \
                f'no JPEGImages* folder in {src}'
            raise FileNotFoundError(
                f'no image {image_id}.jpg for {xml_path} (searched: '
                f'{searched}): unzip JPEGImages-trainval.zip and '
                f'JPEGImages-test.zip into {src}')
        width, height = image_size(image_path)
        images.append(dict(id=coco_id,
                           file_name=image_path.relative_to(src).as_posix(),
                           width=width, height=height))
        for annotation in parse_xml(xml_path, width, height, aliases,
                                    skip_degenerate, summary):
            annotations.append(dict(image_id=coco_id, **annotation))
    return coco_dict(f'DIOR {split} (horizontal boxes)', images, annotations,
                     CLASSES), summary


def _alias(text: str) -> Tuple[str, str]:
    name, sep, target = text.partition('=')
    if not sep or not name or target not in CLASSES:
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected NAME=CLASS with CLASS one of {CLASSES}')
    return name, target


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    """The command-line arguments."""
    parser = converter_parser(
        "Convert DIOR's XML annotations (horizontal boxes) to a COCO json.",
        src_help='the DIOR folder (JPEGImages-trainval/, JPEGImages-test/, '
        'Annotations/, ImageSets/)')
    parser.add_argument('--split', choices=SPLITS, required=True,
                        help='the images to convert (trainval: train + val)')
    parser.add_argument('--ann-dir', type=Path, default=None,
                        help='the folder of horizontal-box XMLs, if not '
                        'Annotations/Horizontal Bounding Boxes/ or '
                        'Annotations/ of --src')
    parser.add_argument('--class-alias', type=_alias, action='append',
                        default=[], metavar='NAME=CLASS',
                        help='read class NAME of the XMLs as CLASS '
                        '(repeatable)')
    parser.add_argument('--skip-degenerate', action='store_true',
                        help='leave boxes with no area inside their image '
                        'out (counted) instead of failing')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Convert, write the json and print the summary; exit 1 on bad input."""
    args = parse_args(argv)
    run_converter(lambda: convert_dior(args.src, args.split, args.ann_dir,
                                       dict(args.class_alias),
                                       args.skip_degenerate), args.out)


if __name__ == '__main__':
    main()
