"""The synthetic drone generator: deterministic, cached, exact boxes, and
loadable by mmdet."""
import hashlib
import json
import os
from pathlib import Path
from typing import Dict

import numpy as np
import pytest
from mmdet.registry import DATASETS
from mmdet.utils import register_all_modules

from zoomdet_mm.datasets import (SyntheticDroneDataset, SyntheticDroneSpec,
                                 make_synthetic_drone)
from zoomdet_mm.datasets import synthetic_drone as sd

SPEC = SyntheticDroneSpec(num_train=3, num_val=2, width=320, height=240)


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
    (generated / 'val' / '000001.jpg').rename(generated / 'moved.jpg')
    try:
        assert not sd.is_cached(str(generated), SPEC, seed=3)
    finally:
        (generated / 'moved.jpg').rename(generated / 'val' / '000001.jpg')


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


def test_loads_as_an_mmdet_dataset(generated):
    register_all_modules(init_default_scope=True)
    dataset = DATASETS.build(dict(
        type='SyntheticDroneDataset', data_root=str(generated) + '/',
        ann_file='annotations/val.json', data_prefix=dict(img='val/'),
        pipeline=[dict(type='LoadImageFromFile'),
                  dict(type='LoadAnnotations', with_bbox=True)]))
    assert isinstance(dataset, SyntheticDroneDataset)
    assert dataset.metainfo['classes'] == ('swimmer', 'boat', 'buoy')
    coco = json.loads((generated / 'annotations' / 'val.json').read_text())
    assert len(dataset) == 2
    item = dataset[0]
    first = [a for a in coco['annotations'] if a['image_id'] == 1]
    assert item['img'].shape == (240, 320, 3)
    assert len(item['gt_bboxes']) == len(first)
    x, y, w, h = first[0]['bbox']
    assert np.allclose(item['gt_bboxes'].tensor[0].numpy(),
                       [x, y, x + w, y + h])


def test_bad_spec_names_the_problem():
    with pytest.raises(ValueError, match='at least 64'):
        SyntheticDroneSpec(width=32)
