"""Zero offsets train like the plain detector (docs/design.md sec. 4).

With a fresh OffsetNet (its last conv starts at zero, so its offsets are
zero: the uniform grid), the source the size of the canvas (the tiny
pipeline's plain ``Resize``) and ``box_transform='exact'``, the ZoomDet
detector must see the plain detector's input and GT: every training loss
(all but the zoom loss and its log values) and every detector gradient
equal those of the same weights behind mmdet's ``DetDataPreprocessor``.
"""
import copy

import pytest
import torch
from tiny_configs import tiny_detector_cfg
from zoom_helpers import build_detector, first_batch, zoomdet_cfg

import zoomdet_mm

KINDS = ['faster_rcnn', 'retinanet', 'fcos']


def _values(losses: dict) -> dict:
    """Loss dict -> flat tensors (RPN returns lists per level); the zoom's
    own entries (``loss_zoom``, ``zoom_*`` log values) left out."""
    out = {}
    for k, v in losses.items():
        if k == 'loss_zoom' or k.startswith('zoom_'):
            continue
        out[k] = torch.stack([x.reshape(()) for x in v]) if isinstance(
            v, (list, tuple)) else v.detach().reshape(-1)
    return out


def losses_and_grads(model: torch.nn.Module, batch: dict):
    """``train_step``'s losses on ``batch`` and the detector's gradients
    (the data preprocessor's left out); the RNG reset first, so that
    samplers (Faster R-CNN's RPN and RoI sampling) draw the same."""
    model.zero_grad(set_to_none=True)
    torch.manual_seed(0)
    data = model.data_preprocessor(copy.deepcopy(batch), True)
    losses = model(**data, mode='loss')
    loss, _ = model.parse_losses(losses)
    loss.backward()
    grads = {n: p.grad.detach().clone() for n, p in model.named_parameters()
             if p.grad is not None and not n.startswith('data_preprocessor.')}
    return {k: v.detach() for k, v in _values(losses).items()}, grads, data


def zoom_and_plain(kind: str, data: dict, work_dir: str,
                   **preprocessor):
    """The plain tiny detector and its ZoomDet twin with the same weights
    (the twin's OffsetNet keeps its fresh, zero-offset weights)."""
    plain_cfg = tiny_detector_cfg(kind, data, work_dir)
    plain = build_detector(plain_cfg).train()
    zoom = build_detector(zoomdet_cfg(kind, data, work_dir,
                                      **preprocessor)).train()
    missing, unexpected = zoom.load_state_dict(plain.state_dict(),
                                               strict=False)
    assert not unexpected
    prefix = 'data_preprocessor.zoom_generator.offset_net.'
    assert missing and all(k.startswith(prefix) for k in missing)
    zoomdet_mm.attach(zoom)
    return plain_cfg, plain, zoom


@pytest.mark.parametrize('resize', ['1x', '0.8x'])
@pytest.mark.parametrize('kind', KINDS)
def test_zero_offsets_exact_boxes_train_like_the_plain_detector(
        kind, resize, tiny_coco, tmp_path):
    """Every loss and every detector gradient equal (1e-5), with the tiny
    images as they are (integer GT boxes) and resized by 0.8 (GT boxes off
    the pixel lattice, where 'nearest' would move them). A failure means
    the zoom changes what a uniform grid must leave alone: the canvas
    pixels (warp, normalisation, padding), the GT boxes or the metainfo
    the heads read (img_shape, pad_shape, batch_input_shape)."""
    cfg, plain, zoom = zoom_and_plain(kind, tiny_coco, str(tmp_path),
                                      box_transform='exact')
    assert not any(p.abs().sum() for p in
                   zoom.data_preprocessor.zoom_generator.offset_net
                   .offset_conv.parameters())
    if resize == '0.8x':
        _fractional_resize(cfg)
    batch = first_batch(cfg, 'train')
    want, want_grads, want_data = losses_and_grads(plain, batch)
    got, got_grads, got_data = losses_and_grads(zoom, batch)
    # the same canvas up to float rounding of the identity grid's sample
    # positions (~1e-6 px; 3e-4 of 255 for FCOS's caffe std of 1)
    scale = float(want_data['inputs'].abs().max())
    torch.testing.assert_close(got_data['inputs'], want_data['inputs'],
                               rtol=0, atol=1e-5 * scale)
    assert got.keys() == want.keys() and len(want) >= 2
    for key in want:
        assert torch.allclose(got[key], want[key], rtol=1e-5, atol=1e-7), \
            (key, got[key], want[key])
    assert got_grads.keys() == want_grads.keys()
    for name in want_grads:
        torch.testing.assert_close(got_grads[name], want_grads[name],
                                   rtol=1e-4, atol=1e-6, msg=name)


def _fractional_resize(cfg) -> None:
    """Train at 0.8x: the source (and canvas) 77 x 102, GT boxes off the
    pixel lattice."""
    for step in cfg.train_dataloader.dataset.pipeline:
        if step['type'] == 'Resize':
            step['scale'] = (102, 77)


def _boxes(sample) -> torch.Tensor:
    b = sample.gt_instances.bboxes
    return b.tensor if hasattr(b, 'tensor') else b


def nearest_vs_plain(kind: str, data: dict, work_dir: str) -> dict:
    """Relative loss differences of box_transform='nearest' from the plain
    detector at zero offsets, and how far the GT boxes moved."""
    cfg, plain, zoom = zoom_and_plain(kind, data, work_dir,
                                      box_transform='nearest')
    _fractional_resize(cfg)
    batch = first_batch(cfg, 'train')
    want, _, want_data = losses_and_grads(plain, batch)
    got, _, got_data = losses_and_grads(zoom, batch)
    boxes = [(_boxes(g), _boxes(w)) for g, w in zip(
        got_data['data_samples'], want_data['data_samples'])]
    shift = torch.cat([(g - w).abs().flatten() for g, w in boxes])
    rel = {k: float(((got[k] - want[k]).abs()
                     / want[k].abs().clamp(min=1e-12)).max()) for k in want}
    return dict(rel=rel, max_shift=float(shift.max()),
                mean_shift=float(shift.mean()),
                snapped=bool(all(torch.equal(g, g.round()) for g, _ in
                                 boxes)))


@pytest.mark.parametrize('kind', KINDS)
def test_nearest_boxes_snap_to_the_pixel_lattice(kind, tiny_coco, tmp_path,
                                                 capsys):
    """box_transform='nearest' (the paper's) at zero offsets: each GT corner
    snaps to the nearest canvas pixel corner, so off-lattice boxes move by
    up to half a pixel and the losses differ a little; the differences
    are printed (docs/usage.md)."""
    result = nearest_vs_plain(kind, tiny_coco, str(tmp_path))
    with capsys.disabled():
        print(f'\n{kind} nearest vs plain at 0.8x: {result}')
    assert result['snapped']
    assert 0.05 < result['max_shift'] <= 0.5 + 1e-5
    assert max(result['rel'].values()) > 1e-5  # the snap shows
