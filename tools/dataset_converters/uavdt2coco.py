"""Convert UAVDT Benchmark-M (DET) annotations to a COCO json.

Native layout::

    SRC/UAV-benchmark-M/M0101/img000001.jpg ...
    SRC/UAV-benchmark-MOTD_v1.0/GT/M0101_gt_whole.txt
    SRC/UAV-benchmark-MOTD_v1.0/GT/M0101_gt_ignore.txt

Each ground-truth line is ``frame_index,target_id,bbox_left,bbox_top,
bbox_width,bbox_height,out-of-view,occlusion,object_category``: integers,
absolute pixels, a trailing comma allowed, blank lines skipped. Categories
1 car, 2 truck, 3 bus become COCO categories 1..3. ``*_gt_ignore.txt`` has
the same format and marks each frame's ignored areas.

Every frame of the split's sequences becomes an image, ``file_name``
relative to ``SRC/UAV-benchmark-M`` (``M0101/img000001.jpg``), with its
``sequence`` and ``frame`` index; target id, out-of-view and occlusion are
kept as annotation attributes. Boxes of zero width or height are kept and
counted (mmdet's ``CocoDataset`` skips boxes under 1 px when it loads them).

Ignored areas are written as in ``visdrone2coco.py`` (see its docstring for
the reasons): one ``iscrowd=1`` annotation per class, so that mmdet loads
them as ``ignore_flag=1`` instances and COCO evaluation ignores detections
of any class inside them.

Usage::

    python tools/dataset_converters/uavdt2coco.py --src data/UAVDT \\
        --split train --out data/UAVDT/annotations/train.json
"""
import argparse
import re
from dataclasses import dataclass
from pathlib import Path
from typing import (Container, Dict, List, NamedTuple, Optional, Sequence,
                    Tuple)

from zoomdet_mm.datasets.converters import (AnnotationFormatError,
                                            ConversionSummary, coco_dict,
                                            converter_parser,
                                            crowd_annotations, image_size,
                                            ignored_region_line, int_fields,
                                            progress, run_converter,
                                            zero_size_line)

CLASSES = ('car', 'truck', 'bus')
# Native ids of the classes, also their COCO category ids.
OBJECT_CATEGORIES = range(1, len(CLASSES) + 1)
NUM_FIELDS = 9
FRAME_FILE = re.compile(r'img(\d+)\.jpg')

# The DET (and MOT) split of UAV-benchmark-M: 30 training and 20 test
# sequences, as listed by the attribute files ``M_attr/train/*_attr.txt``
# and ``M_attr/test/*_attr.txt`` released with the benchmark (Du et al.,
# "The Unmanned Aerial Vehicle Benchmark: Object Detection and Tracking",
# ECCV 2018). UAV detection papers train and test on it, e.g. ClusDet (Yang
# et al., ICCV 2019), which reports 23,258 training and 15,069 test images,
# and GLSAN (Deng et al., IEEE TIP 2021).
TRAIN_SEQUENCES = (
    'M0101', 'M0201', 'M0202', 'M0204', 'M0206', 'M0207', 'M0210', 'M0301',
    'M0401', 'M0402', 'M0501', 'M0603', 'M0604', 'M0605', 'M0702', 'M0703',
    'M0704', 'M0901', 'M0902', 'M1002', 'M1003', 'M1005', 'M1006', 'M1008',
    'M1102', 'M1201', 'M1202', 'M1304', 'M1305', 'M1306')
TEST_SEQUENCES = (
    'M0203', 'M0205', 'M0208', 'M0209', 'M0403', 'M0601', 'M0602', 'M0606',
    'M0701', 'M0801', 'M0802', 'M1001', 'M1004', 'M1007', 'M1009', 'M1101',
    'M1301', 'M1302', 'M1303', 'M1401')
SPLITS = {
    'train': TRAIN_SEQUENCES,
    'test': TEST_SEQUENCES,
    'all': tuple(sorted(TRAIN_SEQUENCES + TEST_SEQUENCES)),
}


class UAVDTBox(NamedTuple):
    """One line of a UAVDT ``*_gt_whole.txt`` or ``*_gt_ignore.txt``."""
    frame: int
    target_id: int
    left: int
    top: int
    width: int
    height: int
    out_of_view: int
    occlusion: int
    category: int


@dataclass
class UAVDTSummary(ConversionSummary):
    """What a conversion wrote, for the printed report."""
    num_sequences: int = 0
    images_without_boxes: int = 0
    ignored_regions: int = 0
    zero_size_boxes: int = 0

    def report(self) -> str:
        """A human-readable multi-line summary."""
        return '\n'.join([
            f'sequences: {self.num_sequences}',
            f'images: {self.num_images} ({self.images_without_boxes} '
            'without any box or ignored region)',
            *self.box_lines(CLASSES),
            ignored_region_line(self.ignored_regions),
            zero_size_line(self.zero_size_boxes)])


def parse_line(text: str, path: Path, line_no: int,
               frames: Container[int], is_ignore_file: bool
               ) -> Optional[UAVDTBox]:
    """Parse one ground-truth line; None for a blank line.

    Args:
        text: the line.
        path, line_no: where it comes from, for error messages.
        frames: the frame indices that have an image.
        is_ignore_file: the line marks an ignored area, whose category field
            is not checked.

    Raises:
        AnnotationFormatError: wrong field count, a non-integer field, a
            negative width or height, a frame without an image or (outside
            ignore files) an unknown category.
    """
    text = text.strip()
    values = int_fields(text, path, line_no, NUM_FIELDS)
    if values is None:
        return None
    box = UAVDTBox(*values)
    if box.width < 0 or box.height < 0:
        raise AnnotationFormatError(
            path, f'negative width or height: {text!r}', line_no)
    if box.frame not in frames:
        raise AnnotationFormatError(
            path, f'frame {box.frame} has no image '
            f'img{box.frame:06d}.jpg: {text!r}', line_no)
    if not is_ignore_file and box.category not in OBJECT_CATEGORIES:
        raise AnnotationFormatError(
            path, f'unknown object_category {box.category}: {text!r}',
            line_no)
    return box


def read_annotation_file(path: Path, frames: Container[int],
                         is_ignore_file: bool) -> List[UAVDTBox]:
    """All boxes of one ground-truth file, in file order; it must exist."""
    if not path.is_file():
        raise FileNotFoundError(f'no annotation file {path}')
    with path.open() as f:
        boxes = (parse_line(text, path, line_no, frames, is_ignore_file)
                 for line_no, text in enumerate(f, start=1))
        return [box for box in boxes if box is not None]


def list_frames(sequence_dir: Path) -> Dict[int, Path]:
    """The frame images of a sequence folder, by frame index, in order.

    Raises:
        FileNotFoundError: the folder is missing or holds no frame.
    """
    if not sequence_dir.is_dir():
        raise FileNotFoundError(f'no sequence folder {sequence_dir}')
    frames = {}
    for path in sorted(sequence_dir.iterdir()):
        match = FRAME_FILE.fullmatch(path.name)
        if match:
            frames[int(match.group(1))] = path
    if not frames:
        raise FileNotFoundError(f'no frame images img*.jpg in {sequence_dir}')
    return frames


def convert_uavdt(src: Path, split: str) -> Tuple[Dict, UAVDTSummary]:
    """Build the COCO dict of one UAVDT-DET split.

    Args:
        src: the folder holding ``UAV-benchmark-M/`` and
            ``UAV-benchmark-MOTD_v1.0/``.
        split: ``'train'``, ``'test'`` or ``'all'`` (see ``SPLITS``).

    Returns:
        The COCO dict and a summary of what it holds.

    Raises:
        FileNotFoundError: a folder, sequence or ground-truth file is missing.
        AnnotationFormatError: a malformed ground-truth line.
    """
    image_root = src / 'UAV-benchmark-M'
    gt_dir = src / 'UAV-benchmark-MOTD_v1.0' / 'GT'
    for folder in (image_root, gt_dir):
        if not folder.is_dir():
            raise FileNotFoundError(f'no folder {folder}')
    sequences = SPLITS[split]
    summary = UAVDTSummary(num_sequences=len(sequences))
    images, annotations = [], []
    for sequence in progress(sequences, desc=f'UAVDT {split}', unit='seq'):
        frames = list_frames(image_root / sequence)
        objects = read_annotation_file(gt_dir / f'{sequence}_gt_whole.txt',
                                       frames, is_ignore_file=False)
        ignored = read_annotation_file(gt_dir / f'{sequence}_gt_ignore.txt',
                                       frames, is_ignore_file=True)
        image_ids = {}
        for frame, path in frames.items():
            width, height = image_size(path)
            image_ids[frame] = len(images) + 1
            images.append(dict(id=image_ids[frame],
                               file_name=f'{sequence}/{path.name}',
                               width=width, height=height, sequence=sequence,
                               frame=frame))
        for box in objects:
            summary.boxes_per_class[CLASSES[box.category - 1]] += 1
            annotations.append(
                dict(image_id=image_ids[box.frame], category_id=box.category,
                     bbox=[box.left, box.top, box.width, box.height],
                     area=box.width * box.height, iscrowd=0,
                     target_id=box.target_id, out_of_view=box.out_of_view,
                     occlusion=box.occlusion))
        for box in ignored:
            annotations += crowd_annotations(
                image_ids[box.frame],
                [box.left, box.top, box.width, box.height],
                box.width * box.height, OBJECT_CATEGORIES)
        summary.ignored_regions += len(ignored)
        summary.zero_size_boxes += sum(box.width * box.height == 0
                                       for box in objects + ignored)
        summary.images_without_boxes += len(
            set(frames) - {box.frame for box in objects + ignored})
    summary.num_images = len(images)
    return coco_dict(f'UAVDT Benchmark-M (DET) {split}', images, annotations,
                     CLASSES), summary


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    """The command-line arguments."""
    parser = converter_parser(
        'Convert UAVDT Benchmark-M (DET) annotations to a COCO json.',
        src_help='folder with UAV-benchmark-M/ and UAV-benchmark-MOTD_v1.0/')
    parser.add_argument('--split', choices=sorted(SPLITS), required=True,
                        help='the sequences to convert')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> None:
    """Convert, write the json and print the summary; exit 1 on bad input."""
    args = parse_args(argv)
    run_converter(lambda: convert_uavdt(args.src, args.split), args.out)


if __name__ == '__main__':
    main()
