"""Images of different sizes in one batch, under a non-zero zoom: each image
must be zoomed, and predicted, as if it were alone.

The field is the real OffsetNet's (eval mode, a fixed non-zero last conv),
for both fields the preprocessor reads from it (``'offsets'``, the paper's,
and ``'separable'``). Two cases:

- sizes that pad to the same batch shape (60 x 90 and 64 x 96, pad divisor
  32): the whole prediction of each image must be the same alone and in
  the batch;
- sizes that pad differently (64 x 96 and 96 x 128): mmdet's own detectors
  are not padding-invariant (the plain tiny RetinaNet gives the 64 x 96
  image 69 boxes alone and 89 in that batch: anchors over the padding), so
  predictions are not compared; but the image's own *grid* and its canvas
  pixels must not depend on what it is batched with.
"""
import copy

import pytest
import torch
from tiny_data import make_tiny_coco
from zoom_helpers import build_detector, first_batch, zoomdet_cfg

import zoomdet_mm
from zoomdet_mm.structures import ZoomGrid

SIZES = [(60, 90), (64, 96), (96, 128)]  # (h, w)
FIELDS = ['offsets', 'separable']


@pytest.fixture(scope='module')
def sets(tmp_path_factory):
    root = tmp_path_factory.mktemp('mixed')
    return {size: make_tiny_coco(str(root / f'{size[0]}x{size[1]}'),
                                 num_images=1, size=size, seed=i + 1)
            for i, size in enumerate(SIZES)}


def _cfg(sets, size, work_dir, **preprocessor):
    """The tiny RetinaNet on the ``size`` set, its images kept at their
    size (the resize scale is their own)."""
    cfg = zoomdet_cfg('retinanet', sets[size], work_dir, **preprocessor)
    for step in cfg.test_dataloader.dataset.pipeline:
        if step['type'] == 'Resize':
            step['scale'] = (size[1], size[0])
    return cfg


def zoomdet(sets, work_dir, field, deep=False):
    """A ZoomDet RetinaNet whose OffsetNet outputs a fixed non-zero field.

    A fresh OffsetNet's residual branches start at zero (mmdet's
    zero-initialised last BN of each block), so its output only sees a few
    pixels around each cell; ``deep`` switches them on, as training does,
    and the output then sees the whole small image (and the padding)."""
    model = build_detector(_cfg(sets, SIZES[-1], work_dir,
                                field=field)).eval()
    net = model.data_preprocessor.zoom_generator.offset_net
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        net.offset_conv.weight.copy_(
            torch.randn(net.offset_conv.weight.shape, generator=gen)
            * (0.05 if field == 'offsets' else 0.3))
        if deep:
            for module in net.modules():
                if isinstance(module, torch.nn.BatchNorm2d):
                    module.weight.fill_(1.0)
    zoomdet_mm.attach(model)
    return model


def _predict(model, batch):
    """Per image: its grid's canvas points, its valid canvas and its
    predictions (boxes, scores, labels)."""
    with torch.no_grad():
        data = model.data_preprocessor(copy.deepcopy(batch), False)
        out = []
        for i, s in enumerate(data['data_samples']):
            h, w = s.img_shape
            out.append(dict(grid=s.zoom_grid.points(0).clone(),
                            canvas=data['inputs'][i, :, :h, :w].clone()))
        preds = model(**data, mode='predict')
    for o, p in zip(out, preds):
        o.update(boxes=p.pred_instances.bboxes, scores=p.pred_instances.scores,
                 labels=p.pred_instances.labels)
    return out


def _alone_and_batched(sets, work_dir, field, sizes, deep=False):
    model = zoomdet(sets, work_dir, field, deep)
    singles = [first_batch(_cfg(sets, s, work_dir), 'test', batch_size=1)
               for s in sizes]
    batch = {k: sum((b[k] for b in singles), []) for k in singles[0]}
    alone = [_predict(model, b)[0] for b in singles]
    return alone, _predict(model, batch)


def _assert_zoomed(result):
    """The field really zooms: the grid is off the uniform one by > 0.5 px."""
    h, w = result['grid'].shape[:2]
    uniform = ZoomGrid.uniform([(h, w)], [(h, w)]).points(0)
    assert (result['grid'] - uniform).abs().max() > 0.5


@pytest.mark.parametrize('field', FIELDS)
def test_same_padding_mixed_sizes_predict_as_alone(field, sets, tmp_path):
    """60 x 90 and 64 x 96 share the padded shape: each image's grid,
    canvas and predictions are the same alone and in the batch. A failure
    means the batch mixes the images' bookkeeping (a shape, a scale or the
    unwarp taken from the other image or from the batch)."""
    alone, batched = _alone_and_batched(sets, str(tmp_path), field,
                                        SIZES[:2])
    for a, b in zip(alone, batched):
        _assert_zoomed(a)
        torch.testing.assert_close(b['grid'], a['grid'], rtol=0, atol=1e-4)
        torch.testing.assert_close(b['canvas'], a['canvas'], rtol=0,
                                   atol=1e-4)
        assert len(a['boxes']) > 0
        torch.testing.assert_close(b['boxes'], a['boxes'], rtol=0,
                                   atol=1e-3)
        torch.testing.assert_close(b['scores'], a['scores'], rtol=0,
                                   atol=1e-5)
        assert torch.equal(b['labels'], a['labels'])


@pytest.mark.parametrize('field, deep', [('offsets', False),
                                         ('separable', False),
                                         ('offsets', True)])
def test_the_grid_of_an_image_does_not_depend_on_its_batch(field, deep, sets,
                                                           tmp_path):
    """BUG (issue 12), fails today: 64 x 96 batched with 96 x 128 gets
    another grid than alone. With a fresh OffsetNet its offsets over the
    image's valid cells are the same alone and batched, and still:
    'offsets': ``ZoomGrid.from_offsets`` upsamples the offsets to the
    *padded* canvas, so the last half cell (8 px) at the right and bottom
    interpolates toward the padding cells' offsets (up to 1.6 px here; the
    rest of the grid is exact) instead of holding the image's edge value.
    'separable': the densities are means over every row / column of the
    padded offset map, padding included, and are spread over the padded
    canvas, so the whole grid moves (1.6 px). ``deep`` (a trained-like
    OffsetNet): its convolutions see the padding's activations, and the
    offsets of every valid cell change (by up to 0.32 of the half width,
    the largest offset being 0.89), and the grid by up to 15.9 px."""
    alone, batched = _alone_and_batched(sets, str(tmp_path), field,
                                        SIZES[1:], deep)
    for i, (a, b) in enumerate(zip(alone, batched)):
        _assert_zoomed(a)
        torch.testing.assert_close(b['grid'], a['grid'], rtol=0, atol=1e-4,
                                   msg=lambda m: f'image {i} grid: {m}')
        torch.testing.assert_close(b['canvas'], a['canvas'], rtol=0,
                                   atol=1e-4,
                                   msg=lambda m: f'image {i} canvas: {m}')
