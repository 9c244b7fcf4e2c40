"""The two rows of the synthetic drone benchmark differ by the zoom alone."""
import os.path as osp

import pytest
from mmengine.config import Config

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
FOLDER = osp.join(REPO, 'configs', 'synthetic')
UNIFORM = 'fcos_r18-slim_uniform_512x384_synthetic-drone.py'
ZOOMDET = 'fcos_r18-slim_zoomdet_512x384_synthetic-drone.py'
#: ZoomDet as first measured: the rows trained on it are built on it.
ZOOMDET_V1 = '_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
PARENT_KEYS = ('mean', 'std', 'bgr_to_rgb', 'pad_size_divisor')


def load(name: str) -> dict:
    return Config.fromfile(osp.join(FOLDER, name)).to_dict()


def test_same_detector_schedule_data_and_evaluation():
    uniform, zoomdet = load(UNIFORM), load(ZOOMDET)
    for key in ('train_cfg', 'param_scheduler', 'randomness',
                'val_evaluator', 'test_evaluator', 'default_hooks'):
        assert uniform[key] == zoomdet[key], key
    model_u, model_z = dict(uniform['model']), dict(zoomdet['model'])
    pre_u, pre_z = model_u.pop('data_preprocessor'), model_z.pop(
        'data_preprocessor')
    assert model_u == model_z
    assert model_u['backbone']['init_cfg'] is None  # learned from scratch
    assert {k: pre_u[k] for k in PARENT_KEYS} == {
        k: pre_z[k] for k in PARENT_KEYS}
    assert (pre_u['type'], pre_z['type']) == ('DetDataPreprocessor',
                                              'ZoomDetDataPreprocessor')
    # the offset network learns at the detector's rate
    assert uniform['optim_wrapper'] == zoomdet['optim_wrapper']
    assert zoomdet['custom_hooks'] == [{'type': 'BoxWarpHook'}]
    assert 'custom_hooks' not in uniform or not uniform['custom_hooks']


def test_same_canvas_the_zoom_samples_from_the_full_frame():
    uniform, zoomdet = load(UNIFORM), load(ZOOMDET)
    for split in ('train', 'val', 'test'):
        loader_u = dict(uniform[f'{split}_dataloader'])
        loader_z = dict(zoomdet[f'{split}_dataloader'])
        data_u, data_z = dict(loader_u.pop('dataset')), dict(
            loader_z.pop('dataset'))
        assert loader_u == loader_z  # batch, sampler, workers
        steps_u, steps_z = data_u.pop('pipeline'), data_z.pop('pipeline')
        assert data_u == data_z
        assert [t['type'] for t in steps_z] == [
            'ZoomResize' if t['type'] == 'Resize' else t['type']
            for t in steps_u]
        for t_u, t_z in zip(steps_u, steps_z):
            if t_u['type'] == 'Resize':
                assert t_z['scale'] == t_u['scale'] == (512, 384)
                assert t_z['max_source_scale'] == (1536, 1152)
            elif t_u['type'] == 'PackDetInputs':
                assert 'zoom_canvas_shape' in t_z['meta_keys']
            else:
                assert t_u == t_z


def test_val_and_test_read_their_own_split():
    """val chooses settings, the held-out test split is reported on: never
    the same frames."""
    for name in (UNIFORM, ZOOMDET):
        cfg = load(name)
        for split in ('val', 'test'):
            dataset = cfg[f'{split}_dataloader']['dataset']
            assert dataset['ann_file'] == f'annotations/{split}.json', name
            assert dataset['data_prefix'] == {'img': f'{split}/'}, name
            assert dataset['test_mode'] is True
            coco, dense, zoom = cfg[f'{split}_evaluator']
            assert (coco['type'], dense['type']) == ('CocoMetric',
                                                     'DenseCocoMetric')
            for metric in (coco, dense):
                assert metric['ann_file'] == (dataset['data_root']
                                              + f'annotations/{split}.json')
            assert zoom == {'type': 'ZoomRatioMetric'}
        # otherwise evaluated alike: same pipeline, batch and sampler
        val, test = dict(cfg['val_dataloader']), dict(cfg['test_dataloader'])
        assert val.pop('dataset')['pipeline'] == test.pop(
            'dataset')['pipeline'], name
        assert val == test, name


RANDOM_WARP = 'fcos_r18-slim_random-warp_512x384_synthetic-drone.py'
HIRES = 'fcos_r18-slim_uniform_1024x768_synthetic-drone.py'


def test_zoomdet_is_its_first_measured_config_with_the_range_and_beta_1():
    """The rows built on ZoomDet's first measured settings differ from
    today's ZoomDet by exactly the offset input (and its channels) and
    the zoom loss's beta."""
    zoomdet, first = load(ZOOMDET), load(ZOOMDET_V1)
    pre_z = dict(zoomdet['model'].pop('data_preprocessor'))
    pre_f = dict(first['model'].pop('data_preprocessor'))
    assert (pre_z.pop('offset_input'), pre_f.pop('offset_input', 'area')) \
        == ('area_range', 'area')
    net_z, net_f = pre_z.pop('offset_net'), pre_f.pop('offset_net')
    assert (net_z.pop('in_channels'), net_f.pop('in_channels', 3)) == (6, 3)
    assert net_z == net_f
    loss_z, loss_f = pre_z.pop('zoom_loss'), pre_f.pop('zoom_loss')
    assert (loss_z.pop('beta'), loss_f.pop('beta')) == (1.0, 2.0)
    assert loss_z == loss_f and pre_z == pre_f
    assert zoomdet == first


@pytest.mark.parametrize('detector', ['faster-rcnn', 'retinanet'])
def test_every_detector_zooms_as_fcos(detector):
    """The Faster R-CNN and RetinaNet ZoomDet configs (the shared base's
    zoomdet_preprocessor) zoom exactly as FCOS's, and their zoomdet-paper
    twins differ from them in the zoom settings only."""
    fcos = load(ZOOMDET)['model']['data_preprocessor']
    for name in ('zoomdet', 'zoomdet-paper'):
        zoom = load(f'{detector}_r18-slim_{name}_512x384_synthetic-drone.py')
        uniform = load(f'{detector}_r18-slim_uniform_512x384_'
                       'synthetic-drone.py')
        pre = zoom['model'].pop('data_preprocessor')
        plain = uniform['model'].pop('data_preprocessor')
        assert zoom['model'] == uniform['model']
        assert {k: pre[k] for k in plain if k != 'type'} == {
            k: v for k, v in plain.items() if k != 'type'}
        if name == 'zoomdet':
            assert pre == fcos
        else:
            assert (pre['field'], pre['detection_grad'],
                    pre['box_transform'], pre['zoom_loss']) == (
                'offsets', True, 'nearest',
                {'type': 'ZoomLoss', 'preset': 'authors'})
        for split in ('train', 'val', 'test'):
            assert zoom[f'{split}_dataloader']['dataset']['pipeline'] == \
                load(ZOOMDET)[f'{split}_dataloader']['dataset']['pipeline']


def test_random_warp_is_zoomdet_with_random_offsets_and_no_zoom_loss():
    zoomdet, control = load(ZOOMDET_V1), load(RANDOM_WARP)
    pre_z = dict(zoomdet['model'].pop('data_preprocessor'))
    pre_c = dict(control['model'].pop('data_preprocessor'))
    assert zoomdet['model'] == control['model']
    assert pre_c.pop('offset_net')['type'] == 'RandomOffsets'
    assert pre_z.pop('offset_net')['type'] == 'OffsetNet'
    assert pre_c.pop('zoom_loss')['loss_weight'] == 0.0
    pre_z.pop('zoom_loss')
    assert (pre_z.pop('field'), pre_c.pop('field')) == ('separable',
                                                        'offsets')
    assert pre_z == pre_c
    for key in ('train_dataloader', 'test_dataloader', 'custom_hooks',
                'optim_wrapper', 'param_scheduler', 'test_evaluator'):
        assert zoomdet[key] == control[key], key


def test_hires_reference_is_uniform_on_twice_the_canvas():
    uniform, hires = load(UNIFORM), load(HIRES)
    assert uniform['model'] == hires['model']
    for split in ('train', 'val', 'test'):
        steps_u = uniform[f'{split}_dataloader']['dataset']['pipeline']
        steps_h = hires[f'{split}_dataloader']['dataset']['pipeline']
        assert [t['type'] for t in steps_u] == [t['type'] for t in steps_h]
        for t_u, t_h in zip(steps_u, steps_h):
            if t_u['type'] == 'Resize':
                assert t_h['scale'] == (1024, 768)
            else:
                assert {k: v for k, v in t_u.items() if k != 'backend_args'
                        } == {k: v for k, v in t_h.items()
                              if k != 'backend_args'}


GENERATOR_ROWS = {
    'saliency': 'SaliencyGenerator',
    'fovea-lkde': 'KDEGenerator',
    'fovea-kde': 'KDEGenerator',
    'lzu': 'SaliencyGenerator',
    'fovea-original': 'KDEGenerator',
}


@pytest.mark.parametrize('row', sorted(GENERATOR_ROWS))
def test_generator_rows_are_zoomdet_with_another_generator(row):
    """The comparison rows change the zoom generator (and LZU the box
    space and the backbone wrapper), nothing else: the same detector,
    data, schedule, zoom loss, box transform and evaluation."""
    zoomdet = load(ZOOMDET_V1)
    other = load(f'fcos_r18-slim_{row}_512x384_synthetic-drone.py')
    pre_z = dict(zoomdet['model'].pop('data_preprocessor'))
    pre_o = dict(other['model'].pop('data_preprocessor'))
    if row == 'lzu':
        backbone = other['model'].pop('backbone')
        assert backbone == dict(type='LZUBackbone',
                                backbone=zoomdet['model'].pop('backbone'))
        assert pre_o.pop('box_space') == 'uniform'
    if row == 'fovea-original':  # FOVEA's own training: the detection loss
        head = other['model']['bbox_head']
        assert head.pop('type') == 'FoveaFCOSHead'
        zoomdet['model']['bbox_head'].pop('type')
        assert pre_o.pop('box_space') == 'uniform'
        assert (pre_o.pop('detection_grad'),
                pre_z.pop('detection_grad')) == (True, False)
    assert zoomdet['model'] == other['model']
    assert pre_o.pop('zoom_generator')['type'] == GENERATOR_ROWS[row]
    assert (pre_o.pop('offset_net'), pre_o.pop('field')) == (None, None)
    pre_z.pop('offset_net'), pre_z.pop('field')
    loss_z, loss_o = pre_z.pop('zoom_loss'), pre_o.pop('zoom_loss')
    if row in ('fovea-kde', 'fovea-original'):  # no zoom loss term
        assert loss_o.pop('loss_weight') == 0.0
        loss_z.pop('loss_weight')
    assert loss_z == loss_o
    assert pre_z == pre_o
    for key in ('train_dataloader', 'test_dataloader', 'custom_hooks',
                'optim_wrapper', 'param_scheduler', 'test_evaluator',
                'train_cfg', 'randomness'):
        assert zoomdet[key] == other[key], key


def test_zoomdet_rb_row_moves_the_zoom_to_the_backbone():
    """ZoomDet-rb is ZoomDet's config with OffsetNet dropped and the
    backbone wrapped (the field read off its stride-8, 32-channel level,
    ZoomDet's separable field): the same detector, data, schedule, zoom
    loss, box transform and evaluation; only detection_grad differs."""
    zoomdet = load(ZOOMDET_V1)
    rb = load('fcos_r18-slim_zoomdet-rb_512x384_synthetic-drone.py')
    pre_z = dict(zoomdet['model'].pop('data_preprocessor'))
    pre_r = dict(rb['model'].pop('data_preprocessor'))
    assert rb['model'].pop('backbone') == dict(
        type='FeatureZoomBackbone', in_channels=32, offset_level=1,
        field=pre_z.pop('field'), backbone=zoomdet['model'].pop('backbone'))
    assert zoomdet['model'] == rb['model']
    assert pre_r.pop('zoom_on') == 'features'
    # chosen on val (the config says why)
    assert (pre_r.pop('detection_grad'), pre_z.pop('detection_grad')) == (
        True, False)
    assert (pre_r.pop('offset_net'), pre_r.pop('field')) == (None, None)
    pre_z.pop('offset_net')
    assert pre_z == pre_r
    for key in ('train_dataloader', 'test_dataloader', 'custom_hooks',
                'optim_wrapper', 'param_scheduler', 'test_evaluator',
                'train_cfg', 'randomness'):
        assert zoomdet[key] == rb[key], key


def test_worker_input_config_is_zoomdet_packing_the_offset_input():
    """The worker-input twin differs from ZoomDet's config in its packing
    steps alone (train, val, test, tta): PackZoomDetInputs with the
    preprocessor's offset_input and downsample and the same meta keys."""
    zoomdet = load(ZOOMDET)
    twin = load('fcos_r18-slim_zoomdet-worker-input_512x384_'
                'synthetic-drone.py')
    pre = zoomdet['model']['data_preprocessor']

    def packs(pipeline):
        """The pipeline's packing steps, replaced by their type."""
        steps, found = [], []
        for step in pipeline:
            if step['type'] == 'TestTimeAug':
                inner = [packs(views) for views in step['transforms']]
                steps.append([s for s, _ in inner])
                found += [p for _, ps in inner for p in ps]
            elif step['type'].startswith('Pack'):
                steps.append('pack')
                found.append(step)
            else:
                steps.append(step)
        return steps, found

    pipelines = [(zoomdet[f'{s}_dataloader']['dataset']['pipeline'],
                  twin[f'{s}_dataloader']['dataset']['pipeline'])
                 for s in ('train', 'val', 'test')]
    pipelines.append((zoomdet['tta_pipeline'], twin['tta_pipeline']))
    for theirs, ours in pipelines:
        (steps_z, packs_z), (steps_t, packs_t) = packs(theirs), packs(ours)
        assert steps_z == steps_t and len(packs_z) == len(packs_t) == 1
        assert packs_z[0]['type'] == 'PackDetInputs'
        assert packs_t[0] == dict(
            type='PackZoomDetInputs', offset_input=pre['offset_input'],
            downsample=pre['downsample'], meta_keys=packs_z[0]['meta_keys'])
    skip = ('train_dataloader', 'val_dataloader', 'test_dataloader',
            'tta_pipeline', 'zoom_test_pipeline', 'zoom_meta_keys',
            'zoom_pack', 'zoom_test_pack')
    assert {k: v for k, v in zoomdet.items() if k not in skip} == {
        k: v for k, v in twin.items() if k not in skip}
    for split in ('train', 'val', 'test'):
        loader_z = dict(zoomdet[f'{split}_dataloader'])
        loader_t = dict(twin[f'{split}_dataloader'])
        loader_z['dataset'] = dict(loader_z['dataset'], pipeline=None)
        loader_t['dataset'] = dict(loader_t['dataset'], pipeline=None)
        assert loader_z == loader_t
