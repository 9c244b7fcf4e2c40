"""VisDrone and UAVDT converters: native fixtures in, COCO json out.

The fixture writers here are shared with ``test_uav_datasets.py``.
"""
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Dict, Sequence, Tuple

import pytest
from PIL import Image

TOOLS_DIR = Path(__file__).parents[2] / 'tools' / 'dataset_converters'


def load_tool(name: str) -> ModuleType:
    """Import ``tools/dataset_converters/<name>.py`` (not a package)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name,
                                                      TOOLS_DIR / f'{name}.py')
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


visdrone2coco = load_tool('visdrone2coco')
uavdt2coco = load_tool('uavdt2coco')


def write_image(path: Path, width: int, height: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new('RGB', (width, height), (90, 120, 60)).save(path)


def write_lines(path: Path, lines: Sequence[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(''.join(f'{line}\n' for line in lines))


# name: (width, height, annotation lines)
VISDRONE_IMAGES: Dict[str, Tuple[int, int, Sequence[str]]] = {
    '0000001_00000_d_0000001': (64, 48, [
        '10,5,20,10,1,4,0,0',  # car
        '0,0,8,8,0,0,0,0',  # ignored region
        '30,20,5,6,1,1,0,1,',  # pedestrian, trailing comma
        '',
        '40,30,4,4,1,11,0,0',  # others: an ignored region
        '50,40,0,3,1,10,0,0',  # motor of zero width
    ]),
    '0000002_00000_d_0000002': (32, 24, [
        '1,1,10,10,1,9,1,2',  # bus
    ]),
}


def write_visdrone(src: Path) -> Path:
    """A two-image VisDrone-DET split folder (``VISDRONE_IMAGES``)."""
    for name, (width, height, lines) in VISDRONE_IMAGES.items():
        write_image(src / 'images' / f'{name}.jpg', width, height)
        write_lines(src / 'annotations' / f'{name}.txt', lines)
    return src


UAVDT_FRAME_SIZE = (40, 30)
# sequence: (gt_whole lines, gt_ignore lines); other sequences are empty.
UAVDT_ANNOTATIONS: Dict[str, Tuple[Sequence[str], Sequence[str]]] = {
    'M0101': (['1,1,2,3,10,8,1,1,1', '2,1,3,3,10,8,1,1,1',
               '2,5,20,4,6,5,1,2,3,'], ['2,-1,30,20,8,8,-1,-1,-1']),
    'M0203': (['1,7,0,0,12,6,2,1,2'], []),
}


def write_uavdt(src: Path) -> Path:
    """All 50 UAV-benchmark-M sequences, two frames each, annotated as
    ``UAVDT_ANNOTATIONS`` says."""
    gt_dir = src / 'UAV-benchmark-MOTD_v1.0' / 'GT'
    for sequence in uavdt2coco.SPLITS['all']:
        for frame in (1, 2):
            write_image(src / 'UAV-benchmark-M' / sequence /
                        f'img{frame:06d}.jpg', *UAVDT_FRAME_SIZE)
        objects, ignored = UAVDT_ANNOTATIONS.get(sequence, ([], []))
        write_lines(gt_dir / f'{sequence}_gt_whole.txt', objects)
        write_lines(gt_dir / f'{sequence}_gt_ignore.txt', ignored)
    return src


def annotations_of(coco: Dict, file_name: str, iscrowd: int) -> list:
    image_id = next(image['id'] for image in coco['images']
                    if image['file_name'] == file_name)
    return [ann for ann in coco['annotations']
            if ann['image_id'] == image_id and ann['iscrowd'] == iscrowd]


# --- VisDrone ---------------------------------------------------------------


def test_visdrone_images_and_class_mapping(tmp_path: Path) -> None:
    coco, _ = visdrone2coco.convert_visdrone(write_visdrone(tmp_path))
    assert coco['categories'] == [
        dict(id=i, name=name) for i, name in enumerate(
            ('pedestrian', 'people', 'bicycle', 'car', 'van', 'truck',
             'tricycle', 'awning-tricycle', 'bus', 'motor'), start=1)
    ]
    assert [(image['file_name'], image['width'], image['height'])
            for image in coco['images']] == [
                ('0000001_00000_d_0000001.jpg', 64, 48),
                ('0000002_00000_d_0000002.jpg', 32, 24)]
    objects = annotations_of(coco, '0000001_00000_d_0000001.jpg', iscrowd=0)
    assert [(ann['category_id'], ann['bbox'], ann['area'])
            for ann in objects] == [(4, [10, 5, 20, 10], 200),
                                    (1, [30, 20, 5, 6], 30),
                                    (10, [50, 40, 0, 3], 0)]
    bus, = annotations_of(coco, '0000002_00000_d_0000002.jpg', iscrowd=0)
    assert (bus['category_id'], bus['truncation'], bus['occlusion']) == (9, 1,
                                                                         2)
    ids = [ann['id'] for ann in coco['annotations']]
    assert sorted(ids) == list(range(1, len(ids) + 1))


def test_visdrone_ignored_regions_are_crowd_boxes_of_every_class(
        tmp_path: Path) -> None:
    coco, _ = visdrone2coco.convert_visdrone(write_visdrone(tmp_path))
    crowd = annotations_of(coco, '0000001_00000_d_0000001.jpg', iscrowd=1)
    for bbox in ([0, 0, 8, 8], [40, 30, 4, 4]):
        region = [ann for ann in crowd if ann['bbox'] == bbox]
        assert sorted(ann['category_id'] for ann in region) == list(
            range(1, 11))
    assert len(crowd) == 20
    assert not any('ignore' in ann for ann in coco['annotations'])


def test_visdrone_summary_counts(tmp_path: Path) -> None:
    _, summary = visdrone2coco.convert_visdrone(write_visdrone(tmp_path))
    assert summary.num_images == 2
    assert +summary.boxes_per_class == dict(car=1, pedestrian=1, motor=1,
                                            bus=1)
    assert summary.ignored_regions == {
        'category 0 (ignored regions)': 1,
        'category 11 (others)': 1
    }
    assert summary.zero_size_boxes == 1


def test_visdrone_cli_writes_json_and_prints_summary(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / 'out' / 'train.json'
    visdrone2coco.main(
        ['--src', str(write_visdrone(tmp_path / 'src')), '--out',
         str(out)])
    printed = capsys.readouterr().out
    assert 'images: 2' in printed
    assert 'car: 1' in printed
    assert 'ignored regions: 2' in printed
    assert 'zero-width or zero-height boxes (kept): 1' in printed
    assert len(json.loads(out.read_text())['images']) == 2


def test_visdrone_score_zero_is_an_ignored_region(tmp_path: Path) -> None:
    src = write_visdrone(tmp_path)
    write_lines(src / 'annotations' / '0000002_00000_d_0000002.txt',
                ['1,1,10,10,0,9,0,0'])
    coco, summary = visdrone2coco.convert_visdrone(src)
    assert annotations_of(coco, '0000002_00000_d_0000002.jpg', 0) == []
    assert len(annotations_of(coco, '0000002_00000_d_0000002.jpg', 1)) == 10
    assert summary.ignored_regions['score 0'] == 1


@pytest.mark.parametrize('line, reason', [
    ('1,2,3,4,1,4,0', 'expected 8 comma-separated fields, got 7'),
    ('1,2,3,4,1,4,0,0,0', 'expected 8 comma-separated fields, got 9'),
    ('1,2,3.5,4,1,4,0,0', 'non-integer field'),
    ('1,2,x,4,1,4,0,0', 'non-integer field'),
    ('1,2,3,-4,1,4,0,0', 'negative width or height'),
    ('1,2,3,4,1,12,0,0', 'unknown object_category 12'),
    ('1,2,3,4,7,4,0,0', 'ground-truth score must be 0 or 1, got 7'),
])
def test_visdrone_malformed_line_names_file_and_line(tmp_path: Path,
                                                     line: str,
                                                     reason: str) -> None:
    src = write_visdrone(tmp_path)
    bad_file = src / 'annotations' / '0000002_00000_d_0000002.txt'
    write_lines(bad_file, ['1,1,10,10,1,9,0,0', '', line])
    with pytest.raises(visdrone2coco.AnnotationFormatError) as error:
        visdrone2coco.convert_visdrone(src)
    assert str(error.value).startswith(f'{bad_file}:3: {reason}')


def test_visdrone_cli_exits_with_the_error(tmp_path: Path) -> None:
    src = write_visdrone(tmp_path)
    bad_file = src / 'annotations' / '0000002_00000_d_0000002.txt'
    write_lines(bad_file, ['1,2,3'])
    with pytest.raises(SystemExit) as exit_info:
        visdrone2coco.main(['--src', str(src), '--out',
                            str(tmp_path / 'x.json')])
    assert f'{bad_file}:1:' in str(exit_info.value.code)
    assert not (tmp_path / 'x.json').exists()


def test_visdrone_annotation_without_image_is_an_error(
        tmp_path: Path) -> None:
    src = write_visdrone(tmp_path)
    (src / 'images' / '0000002_00000_d_0000002.jpg').unlink()
    with pytest.raises(FileNotFoundError,
                       match='annotation file.* have no image.*0000002'):
        visdrone2coco.convert_visdrone(src)


def test_visdrone_image_without_annotation_is_an_error(
        tmp_path: Path) -> None:
    src = write_visdrone(tmp_path)
    (src / 'annotations' / '0000002_00000_d_0000002.txt').unlink()
    with pytest.raises(FileNotFoundError,
                       match='image.* have no annotation file.*0000002'):
        visdrone2coco.convert_visdrone(src)


# --- UAVDT ------------------------------------------------------------------


def test_uavdt_split_is_the_30_20_benchmark_split() -> None:
    train, test = uavdt2coco.TRAIN_SEQUENCES, uavdt2coco.TEST_SEQUENCES
    assert (len(set(train)), len(set(test))) == (30, 20)
    assert not set(train) & set(test)
    assert set(uavdt2coco.SPLITS['all']) == set(train) | set(test)
    assert {'M0101', 'M1306'} <= set(train)
    assert {'M0203', 'M1401'} <= set(test)


@pytest.mark.parametrize('split, num_sequences',
                         [('train', 30), ('test', 20), ('all', 50)])
def test_uavdt_split_selects_its_sequences(tmp_path: Path, split: str,
                                           num_sequences: int) -> None:
    coco, summary = uavdt2coco.convert_uavdt(write_uavdt(tmp_path), split)
    sequences = {image['sequence'] for image in coco['images']}
    assert sequences == set(uavdt2coco.SPLITS[split])
    assert len(coco['images']) == summary.num_images == 2 * num_sequences
    assert summary.num_sequences == num_sequences


def test_uavdt_images_class_mapping_and_ignored_regions(
        tmp_path: Path) -> None:
    coco, summary = uavdt2coco.convert_uavdt(write_uavdt(tmp_path), 'train')
    assert coco['categories'] == [
        dict(id=1, name='car'),
        dict(id=2, name='truck'),
        dict(id=3, name='bus')
    ]
    frame = next(image for image in coco['images']
                 if image['file_name'] == 'M0101/img000002.jpg')
    assert (frame['width'], frame['height'], frame['sequence'],
            frame['frame']) == (40, 30, 'M0101', 2)
    objects = annotations_of(coco, 'M0101/img000002.jpg', iscrowd=0)
    assert [(ann['category_id'], ann['bbox'], ann['target_id'],
             ann['occlusion']) for ann in objects] == [
                 (1, [3, 3, 10, 8], 1, 1), (3, [20, 4, 6, 5], 5, 2)]
    crowd = annotations_of(coco, 'M0101/img000002.jpg', iscrowd=1)
    assert [(ann['category_id'], ann['bbox']) for ann in crowd] == [
        (category_id, [30, 20, 8, 8]) for category_id in (1, 2, 3)]
    assert annotations_of(coco, 'M0101/img000001.jpg', iscrowd=1) == []
    assert +summary.boxes_per_class == dict(car=2, bus=1)
    assert summary.ignored_regions == 1
    assert summary.images_without_boxes == 2 * 30 - 2


def test_uavdt_test_split_summary(tmp_path: Path,
                                  capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / 'test.json'
    uavdt2coco.main(['--src', str(write_uavdt(tmp_path / 'src')), '--split',
                     'test', '--out', str(out)])
    printed = capsys.readouterr().out
    assert 'sequences: 20' in printed
    assert 'images: 40 (39 without any box or ignored region)' in printed
    assert 'truck: 1' in printed
    assert 'zero-width or zero-height boxes (kept): 0' in printed
    coco = json.loads(out.read_text())
    truck, = coco['annotations']
    assert (truck['category_id'], truck['bbox']) == (2, [0, 0, 12, 6])


@pytest.mark.parametrize('gt_file, line, reason', [
    ('M0101_gt_whole.txt', '1,1,2,3,10,8,1,1', 'expected 9 comma-separated '
     'fields, got 8'),
    ('M0101_gt_whole.txt', '1,1,2,3,10,8,1,1,car', 'non-integer field'),
    ('M0101_gt_whole.txt', '1,1,2,3,-10,8,1,1,1', 'negative width or height'),
    ('M0101_gt_whole.txt', '1,1,2,3,10,8,1,1,4', 'unknown object_category 4'),
    ('M0101_gt_whole.txt', '3,1,2,3,10,8,1,1,1', 'frame 3 has no image '
     'img000003.jpg'),
    ('M0101_gt_ignore.txt', '0,-1,2,3,10,8,-1,-1,-1', 'frame 0 has no image'),
])
def test_uavdt_malformed_line_names_file_and_line(tmp_path: Path,
                                                  gt_file: str, line: str,
                                                  reason: str) -> None:
    src = write_uavdt(tmp_path)
    bad_file = src / 'UAV-benchmark-MOTD_v1.0' / 'GT' / gt_file
    write_lines(bad_file, ['1,1,2,3,10,8,1,1,1', '', line])
    with pytest.raises(uavdt2coco.AnnotationFormatError) as error:
        uavdt2coco.convert_uavdt(src, 'train')
    assert str(error.value).startswith(f'{bad_file}:3: {reason}')


def test_uavdt_missing_sequence_is_an_error(tmp_path: Path) -> None:
    src = write_uavdt(tmp_path)
    for path in (src / 'UAV-benchmark-M' / 'M1401').iterdir():
        path.unlink()
    with pytest.raises(FileNotFoundError, match='no frame images.*M1401'):
        uavdt2coco.convert_uavdt(src, 'test')
    uavdt2coco.convert_uavdt(src, 'train')  # M1401 is a test sequence


# --- what the converters share -----------------------------------------------


def test_one_error_for_every_converter() -> None:
    """A caller catches one AnnotationFormatError (a ValueError) whichever
    converter raised it, as ``run_converter`` does."""
    from zoomdet_mm.datasets.converters import AnnotationFormatError
    for tool in (visdrone2coco, uavdt2coco, load_tool('dior2coco')):
        assert tool.AnnotationFormatError is AnnotationFormatError
    assert issubclass(AnnotationFormatError, ValueError)
    assert str(AnnotationFormatError(Path('a.txt'), 'bad', 3)) == \
        'a.txt:3: bad'
    assert str(AnnotationFormatError(Path('a.xml'), 'bad')) == 'a.xml: bad'
