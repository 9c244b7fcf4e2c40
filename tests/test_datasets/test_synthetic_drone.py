"""The synthetic drone generator: deterministic, cached, exact boxes, three
splits, and loadable by mmdet."""
import dataclasses
import hashlib
import importlib
import json
import os
import os.path as osp
from pathlib import Path
from typing import Dict

import cv2
import numpy as np
import pytest
from mmdet.registry import DATASETS
from mmdet.utils import register_all_modules

from zoomdet_mm.datasets import (SyntheticDroneDataset, SyntheticDroneSpec,
                                 make_synthetic_drone)
from zoomdet_mm.datasets import synthetic_drone as sd

# three split sizes, all different: a count taken from the wrong split shows
SPEC = SyntheticDroneSpec(num_train=3, num_val=2, num_test=4, width=320,
                          height=240)
REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))


def digest(root: Path) -> Dict[str, str]:
    """sha1 of every file under ``root`` but the manifest."""
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob('*'))
            if p.is_file() and p.name != 'manifest.json'}


@pytest.fixture(scope='module')
def generated(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp('synthetic') / 'a'
    make_synthetic_drone(str(root), seed=3, spec=SPEC, workers=1)
    return root


def test_same_seed_same_bytes_whatever_the_workers(generated, tmp_path):
    make_synthetic_drone(str(tmp_path / 'b'), seed=3, spec=SPEC, workers=2)
    assert digest(tmp_path / 'b') == digest(generated)
    make_synthetic_drone(str(tmp_path / 'c'), seed=4, spec=SPEC, workers=1)
    other = digest(tmp_path / 'c')
    assert other.keys() == digest(generated).keys()
    assert other['train/000000.jpg'] != digest(generated)['train/000000.jpg']


def test_a_frame_depends_on_its_index_only():
    longer = SyntheticDroneSpec(num_train=7, num_val=2, width=320,
                                height=240)
    a = sd.render_frame(SPEC, 3, 'train', 2)
    b = sd.render_frame(longer, 3, 'train', 2)
    assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    assert not np.array_equal(a[0], sd.render_frame(SPEC, 3, 'val', 2)[0])


def same_frame(a: tuple, b: tuple) -> bool:
    """Two ``render_frame`` outputs are the same pixels, boxes and labels."""
    return np.array_equal(a[0], b[0]) and a[1:] == b[1:]


def test_a_test_frame_is_not_a_val_or_train_frame():
    for index in range(2):
        test = sd.render_frame(SPEC, 3, 'test', index)
        for split in ('train', 'val'):
            other = sd.render_frame(SPEC, 3, split, index)
            assert not np.array_equal(test[0], other[0]), (split, index)
            assert test[1] != other[1], (split, index)


def test_the_test_split_leaves_train_and_val_as_they_were(monkeypatch):
    """Appending 'test' to SPLITS, or resizing it, redraws no train or val
    frame: caches and results from before the test split stay valid."""
    now = {(split, index): sd.render_frame(SPEC, 3, split, index)
           for split in ('train', 'val') for index in range(2)}
    more_test = dataclasses.replace(SPEC, num_test=9)
    for (split, index), frame in now.items():
        assert same_frame(sd.render_frame(more_test, 3, split, index), frame)
    monkeypatch.setattr(sd, 'SPLITS', ('train', 'val'))  # the old generator
    for (split, index), frame in now.items():
        assert same_frame(sd.render_frame(SPEC, 3, split, index), frame)


def test_num_test_changes_the_test_files_only(generated, tmp_path):
    root = tmp_path / 'fewer'
    manifest = make_synthetic_drone(
        str(root), seed=3, spec=dataclasses.replace(SPEC, num_test=1),
        workers=1)
    ours, theirs = digest(generated), digest(root)
    for split in ('train', 'val'):
        mine = {k: v for k, v in ours.items() if k.startswith(f'{split}/')}
        assert len(mine) == SPEC.frames(split)
        assert mine == {k: v for k, v in theirs.items()
                        if k.startswith(f'{split}/')}
        name = f'annotations/{split}.json'
        assert theirs[name] == ours[name]
    assert sorted(k for k in theirs if k.startswith('test/')) == [
        'test/000000.jpg']
    assert theirs['test/000000.jpg'] == ours['test/000000.jpg']
    assert manifest['counts']['test']['frames'] == 1


def test_the_test_split_is_written(generated):
    coco = json.loads((generated / 'annotations' / 'test.json').read_text())
    names = [i['file_name'] for i in coco['images']]
    assert names == [f'{i:06d}.jpg' for i in range(SPEC.num_test)]
    assert sorted(p.name for p in (generated / 'test').iterdir()) == names
    for name in names:
        image = cv2.imread(str(generated / 'test' / name))
        assert image is not None and image.shape == (240, 320, 3)
    # the annotations are those of the test seed stream, not val's
    _, boxes, labels = sd.render_frame(SPEC, 3, 'test', 0)
    first = [a for a in coco['annotations'] if a['image_id'] == 1]
    assert [a['category_id'] - 1 for a in first] == labels
    assert [[x, y, x + w, y + h] for x, y, w, h in
            (a['bbox'] for a in first)] == boxes
    manifest = json.loads((generated / 'manifest.json').read_text())
    assert manifest['spec']['num_test'] == SPEC.num_test
    assert manifest['counts']['test'] == dict(
        frames=SPEC.num_test, objects=len(coco['annotations']))
    assert manifest['counts']['test']['objects'] > 0


def test_cached_until_the_spec_or_a_file_changes(generated, capsys):
    stamp = os.stat(generated / 'train' / '000000.jpg').st_mtime_ns
    manifest = make_synthetic_drone(str(generated), seed=3, spec=SPEC)
    assert 'cached' in capsys.readouterr().out
    assert os.stat(generated / 'train' / '000000.jpg').st_mtime_ns == stamp
    assert manifest['counts']['train']['frames'] == 3
    assert not sd.is_cached(str(generated), SPEC, seed=4)
    bigger = SyntheticDroneSpec(num_train=4, num_val=2, width=320,
                                height=240)
    assert not sd.is_cached(str(generated), bigger, seed=3)
    assert sd.is_cached(str(generated), SPEC, seed=3)
    for num_test in (SPEC.num_test - 1, SPEC.num_test + 1):
        assert not sd.is_cached(
            str(generated), dataclasses.replace(SPEC, num_test=num_test),
            seed=3)
    for split, name in (('val', '000001.jpg'), ('test', '000003.jpg'),
                        ('annotations', 'test.json')):
        (generated / split / name).rename(generated / 'moved')
        try:
            assert not sd.is_cached(str(generated), SPEC, seed=3), name
        finally:
            (generated / 'moved').rename(generated / split / name)
    assert sd.is_cached(str(generated), SPEC, seed=3)


def test_a_dataset_from_before_the_test_split_is_regenerated(generated,
                                                              tmp_path):
    old = tmp_path / 'old'
    (old / 'annotations').mkdir(parents=True)
    manifest = json.loads((generated / 'manifest.json').read_text())
    del manifest['spec']['num_test'], manifest['counts']['test']
    (old / 'manifest.json').write_text(json.dumps(manifest))
    for split in ('train', 'val'):
        (old / split).mkdir()
        for p in (generated / split).iterdir():
            (old / split / p.name).write_bytes(p.read_bytes())
        name = f'annotations/{split}.json'
        (old / name).write_bytes((generated / name).read_bytes())
    assert not sd.is_cached(str(old), SPEC, seed=3)
    make_synthetic_drone(str(old), seed=3, spec=SPEC, workers=1)
    assert digest(old) == digest(generated)
    assert sd.is_cached(str(old), SPEC, seed=3)


def test_box_is_the_extent_of_the_drawn_pixels():
    rng = np.random.default_rng(0)
    sprite = sd._streak(rng, 17.0)  # one colour: value = 240 * alpha
    image = np.zeros((64, 80, 3), np.float32)
    box = sd._paste(image, sprite, 41.3, 30.8)
    rows, cols = np.nonzero(image[..., 0] >= 240 * sd._ALPHA_IN_BOX - 1e-3)
    assert box == [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]
    assert sd._paste(image, sprite, 2.0, 2.0) is None  # off the frame


def test_objects_are_small_clustered_and_of_every_class():
    spec = SyntheticDroneSpec(num_train=1, num_val=1)
    sizes, labels = [], []
    for index in range(3):
        image, boxes, classes = sd.render_frame(spec, 0, 'train', index)
        assert image.shape == (spec.height, spec.width, 3)
        b = np.array(boxes)
        assert (b[:, :2] >= 0).all() and (b[:, 2] <= spec.width).all() \
            and (b[:, 3] <= spec.height).all()
        sizes += list(np.sqrt((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])))
        labels += classes
    sizes = np.array(sizes)
    assert set(labels) == {0, 1, 2}
    assert 4 <= sizes.min() and sizes.max() < 96
    # after the 3x downsample to a 512 x 384 canvas most are <= 6 px
    assert np.mean(sizes / 3 <= 6) > 0.7
    assert (sizes >= 32).any()  # some COCO-medium boats for AP_m


@pytest.mark.parametrize('split', ['val', 'test'])
def test_loads_as_an_mmdet_dataset(generated, split):
    register_all_modules(init_default_scope=True)
    dataset = DATASETS.build(dict(  # as configs/synthetic/ reads it
        type='SyntheticDroneDataset', data_root=str(generated) + '/',
        ann_file=f'annotations/{split}.json',
        data_prefix=dict(img=f'{split}/'),
        pipeline=[dict(type='LoadImageFromFile'),
                  dict(type='LoadAnnotations', with_bbox=True)]))
    assert isinstance(dataset, SyntheticDroneDataset)
    assert dataset.metainfo['classes'] == ('swimmer', 'boat', 'buoy')
    coco = json.loads(
        (generated / 'annotations' / f'{split}.json').read_text())
    assert len(dataset) == SPEC.frames(split)
    item = dataset[0]
    first = [a for a in coco['annotations'] if a['image_id'] == 1]
    assert item['img'].shape == (240, 320, 3)
    assert len(item['gt_bboxes']) == len(first)
    x, y, w, h = first[0]['bbox']
    assert np.allclose(item['gt_bboxes'].tensor[0].numpy(),
                       [x, y, x + w, y + h])


def test_frames_per_split():
    assert [SPEC.frames(s) for s in sd.SPLITS] == [3, 2, 4]
    assert sd.SPLITS == ('train', 'val', 'test')  # 'test' appended: see SPLITS
    assert SyntheticDroneSpec().frames('test') == 48
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        SPEC.frames('dev')


def test_bad_spec_names_the_problem():
    with pytest.raises(ValueError, match='at least 64'):
        SyntheticDroneSpec(width=32)
    with pytest.raises(ValueError, match='got num_test=0$'):
        SyntheticDroneSpec(num_test=0)
    with pytest.raises(ValueError, match='got num_train=0, num_val=-1$'):
        SyntheticDroneSpec(num_train=0, num_val=-1)


def test_cli_makes_the_test_split_and_reports_it(tmp_path, monkeypatch,
                                                  capsys):
    monkeypatch.syspath_prepend(osp.join(REPO, 'tools'))
    tool = importlib.import_module('make_synthetic_drone')
    manifest = tool.main(['--out', str(tmp_path), '--seed', '1',
                          '--num-train', '1', '--num-val', '1',
                          '--num-test', '2', '--size', '320', '240',
                          '--workers', '1'])
    assert manifest['spec']['num_test'] == 2
    assert {s: c['frames'] for s, c in manifest['counts'].items()} == {
        'train': 1, 'val': 1, 'test': 2}
    assert sorted(p.name for p in (tmp_path / 'test').iterdir()) == [
        '000000.jpg', '000001.jpg']
    out = capsys.readouterr().out
    objects = manifest['counts']['test']['objects']
    assert f'test:  2 frames, {objects} objects' in out
    assert (tmp_path / 'preview.png').is_file()
