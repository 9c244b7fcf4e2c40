"""ZoomDetDataPreprocessor against mmdet's DetDataPreprocessor, case by case.

``enabled=False`` must be the parent exactly (attributes, tensors, samples),
and the zoom at zero offsets with source == canvas must give the parent's
tensors. The cases are those of mmdet 3.3's own preprocessor tests: forward,
channel conversion, padding, ``pad_size_divisor``, padded masks and
semantic maps, ``BatchSyncRandomResize``, ``BatchFixedSizePad`` and
``MultiBranchDataPreprocessor``.
"""
import copy
import random

import numpy as np
import pytest
import torch
import torch.nn as nn
from mmengine.logging import MessageHub

import zoomdet_mm
from mmdet.models.data_preprocessors import (BatchFixedSizePad,
                                             BatchSyncRandomResize,
                                             DetDataPreprocessor,
                                             MultiBranchDataPreprocessor)
from mmdet.registry import MODELS
from mmdet.structures import DetDataSample
from mmdet.structures.bbox import BaseBoxes
from mmdet.testing import demo_mm_inputs
from mmdet.utils import register_all_modules
from zoomdet_mm.structures import clip_and_hold

register_all_modules()

NORM = dict(mean=[123.675, 116.28, 103.53], std=[58.395, 57.12, 57.375])


#: Holders stay alive for the test session: the preprocessor keeps only a
#: weak reference to the detector its hook is on.
_HOLDERS = []


class Holder(nn.Module):
    """The least a detector must be for ``attach``: a module holding the
    data preprocessor."""

    def __init__(self, preprocessor: nn.Module) -> None:
        super().__init__()
        self.data_preprocessor = preprocessor
        _HOLDERS.append(self)


def zoom(**kwargs) -> nn.Module:
    """An enabled ZoomDet preprocessor at zero offsets (a fresh OffsetNet's
    last convolution is zero), exact box transform, hook attached; in eval
    mode, as its batch norms cannot train on 10 x 11 images (the
    ``training`` argument still moves the GT)."""
    pre = MODELS.build(dict(type='ZoomDetDataPreprocessor',
                            box_transform='exact', **kwargs)).eval()
    zoomdet_mm.attach(Holder(pre))
    return pre


def disabled(**kwargs) -> nn.Module:
    return MODELS.build(dict(type='ZoomDetDataPreprocessor', enabled=False,
                             **kwargs))


def boxes(instances) -> torch.Tensor:
    b = instances.bboxes
    return b.tensor if isinstance(b, BaseBoxes) else b


def assert_same(got: dict, want: dict, exact: bool,
                moved: bool = True) -> None:
    """Inputs (bit-exact, or to float32 resampling error of 0-255 values),
    and per sample the shapes in the metainfo, boxes, masks and semantic
    maps. (The zoom's canvas metainfo has ``scale_factor = (1, 1)`` and
    ``ori_shape`` = the canvas by design; the hook restores them.)"""
    if exact:
        assert torch.equal(got['inputs'], want['inputs'])
    else:
        assert got['inputs'].shape == want['inputs'].shape
        torch.testing.assert_close(got['inputs'], want['inputs'], atol=1e-3,
                                   rtol=0)
    if want['data_samples'] is None:
        assert got['data_samples'] is None
        return
    keys = ('img_shape', 'pad_shape', 'batch_input_shape') + (
        ('scale_factor', 'ori_shape') if exact else ())
    for g, w in zip(got['data_samples'], want['data_samples']):
        for key in keys:
            if key in w:
                assert np.allclose(g.metainfo[key], w.metainfo[key]), key
        for key in ('gt_instances', 'ignored_instances'):
            if key in w:
                want_boxes = boxes(getattr(w, key))
                if moved and not exact:  # the zoom holds boxes at >= 1 px
                    h, w_ = g.img_shape
                    want_boxes = clip_and_hold(want_boxes, h, w_, 1.0)
                torch.testing.assert_close(boxes(getattr(g, key)),
                                           want_boxes, atol=1e-4, rtol=0)
        if 'gt_instances' in w and 'masks' in w.gt_instances:
            gm, wm = g.gt_instances.masks, w.gt_instances.masks
            assert (gm.height, gm.width) == (wm.height, wm.width)
            assert np.array_equal(gm.masks, wm.masks)
        if 'gt_sem_seg' in w:
            assert torch.equal(g.gt_sem_seg.sem_seg, w.gt_sem_seg.sem_seg)


def pairs(exact_only: bool = False, **kwargs) -> list:
    """(parent, ours, exact) pairs: the disabled preprocessor and, unless
    ``exact_only``, the enabled one, each beside its own parent (batch
    augments keep state between calls)."""
    out = [(DetDataPreprocessor(**kwargs), disabled(**kwargs), True)]
    if not exact_only:
        out.append((DetDataPreprocessor(**kwargs), zoom(**kwargs), False))
    return out


def run_both(make_data, training: bool, exact_only: bool = False,
             pairs_=None, **kwargs) -> None:
    """Each pair on copies of the same data, with the same random state."""
    for want_pre, pre, exact in pairs_ or pairs(exact_only, **kwargs):
        data = make_data()
        random.seed(0)
        torch.manual_seed(0)
        want = want_pre(copy.deepcopy(data), training)
        random.seed(0)
        torch.manual_seed(0)
        got = pre(copy.deepcopy(data), training)
        assert_same(got, want, exact, moved=training)


def demo(shapes, **kwargs):
    return lambda: demo_mm_inputs(len(shapes), [list(s) for s in shapes],
                                  use_box_type=True, **kwargs)


def with_seg(shapes):
    def make():
        data = demo(shapes, with_mask=True, with_semantic=True)()
        for s, (_, h, w) in zip(data['data_samples'], shapes):
            s.gt_sem_seg.sem_seg = torch.randint(0, 256, (1, h, w),
                                                 generator=torch.Generator()
                                                 .manual_seed(h * w))
        return data
    return make


# ----------------------------------------------------------------------
# enabled=False is the parent
# ----------------------------------------------------------------------
def test_disabled_has_the_parents_attributes_and_no_parameters():
    pre = disabled()
    assert not hasattr(pre, 'mean') and pre._enable_normalize is False
    assert pre.zoom_generator is None and pre.zoom_loss is None
    assert not list(pre.parameters()) and not list(pre.buffers())
    pre = disabled(mean=[0, 0, 0], std=[1, 1, 1])
    assert pre._enable_normalize
    with pytest.raises(AssertionError):
        disabled(mean=[0, 0, 0])
    with pytest.raises(AssertionError):
        disabled(bgr_to_rgb=True, rgb_to_bgr=True)
    resize = dict(type='BatchSyncRandomResize', random_size_range=(320, 320),
                  size_divisor=32, interval=1)
    for pre in (disabled(batch_augments=[resize]),
                zoom(batch_augments=[resize])):
        assert isinstance(pre.batch_augments[0], BatchSyncRandomResize)


def test_disabled_needs_no_hook_and_no_samples():
    pre = disabled(mean=[0, 0, 0], std=[1, 1, 1])
    out = pre({'inputs': [torch.randint(0, 256, (3, 10, 11))]})
    assert out['inputs'].shape == (1, 3, 10, 11)
    assert out['data_samples'] is None


@pytest.mark.parametrize('kwargs', [
    dict(mean=[0, 0, 0], std=[1, 1, 1]),
    dict(mean=[0., 0., 0.], std=[1., 1., 1.], bgr_to_rgb=True),
    dict(**NORM, bgr_to_rgb=True, pad_size_divisor=5),
    dict(**NORM, rgb_to_bgr=True, pad_value=7),
])
@pytest.mark.parametrize('shapes', [[(3, 11, 10)],
                                    [(3, 10, 11), (3, 9, 24)]])
def test_forward_channel_conversion_padding_and_divisor(kwargs, shapes):
    run_both(demo(shapes), training=False, **kwargs)
    run_both(demo(shapes), training=True, **kwargs)


def test_padding_without_samples_is_the_parents():
    def make():
        return {'inputs': [torch.randint(0, 256, (3, 10, 11)),
                           torch.randint(0, 256, (3, 9, 14))]}
    run_both(make, training=False, exact_only=True, **NORM, bgr_to_rgb=True)


def test_pad_mask_and_pad_seg():
    shapes = [(3, 10, 11), (3, 9, 24)]
    run_both(with_seg(shapes), training=True, pad_mask=True,
             mask_pad_value=0, pad_seg=True, seg_pad_value=0)
    run_both(with_seg(shapes), training=True, pad_mask=False, pad_seg=False)


def test_batch_sync_random_resize():
    hub = MessageHub.get_instance('zoomdet_test_batch_sync_random_resize')
    resize = [dict(type='BatchSyncRandomResize', random_size_range=(320, 320),
                   size_divisor=32, interval=1)]
    shapes = [(3, 128, 128), (3, 128, 128)]
    both = pairs(batch_augments=resize)
    for it, training in ((0, True), (1, True), (1, False)):
        hub.update_info('iter', it)
        run_both(demo(shapes), training=training, pairs_=both)
    pre = zoom(batch_augments=resize)
    hub.update_info('iter', 0)
    assert pre(demo(shapes)(), True)['inputs'].shape == (2, 3, 128, 128)
    hub.update_info('iter', 1)
    assert pre(demo(shapes)(), True)['inputs'].shape == (2, 3, 320, 320)
    assert pre(demo(shapes)(), False)['inputs'].shape == (2, 3, 128, 128)


@pytest.mark.parametrize('size, pad_values, pad_both', [
    ((32, 32), (0, 0), False),
    ((32, 32), (0, 0), True),
    ((5, 5), (1, 1), True),  # smaller than the batch: no pad
])
def test_batch_fixed_size_pad(size, pad_values, pad_both):
    augment = [dict(type='BatchFixedSizePad', size=size, img_pad_value=0,
                    pad_mask=True, mask_pad_value=pad_values[0],
                    pad_seg=True, seg_pad_value=pad_values[1])]
    run_both(with_seg([(3, 10, 11), (3, 9, 24)]), training=True,
             pad_mask=pad_both, pad_seg=pad_both, mask_pad_value=0,
             seg_pad_value=0, batch_augments=augment)
    assert isinstance(disabled(batch_augments=augment).batch_augments[0],
                      BatchFixedSizePad)


def multi_branch_data():
    def branch(shapes):
        data = demo_mm_inputs(len(shapes), [list(s) for s in shapes],
                              use_box_type=True)
        return data['inputs'], data['data_samples']
    branches = dict(sup=[(3, 224, 224)],
                    unsup_teacher=[(3, 400, 600), (3, 600, 400)],
                    unsup_student=[(3, 700, 500), (3, 500, 700)])
    inputs, samples = {}, {}
    for name, shapes in branches.items():
        inputs[name], samples[name] = branch(shapes)
    return {'inputs': inputs, 'data_samples': samples}


@pytest.mark.parametrize('enabled', [False, True])
def test_multi_branch(enabled):
    cfg = dict(**NORM, bgr_to_rgb=True, pad_size_divisor=32)
    want_pre = MultiBranchDataPreprocessor(dict(type='DetDataPreprocessor',
                                                **cfg))
    pre = MultiBranchDataPreprocessor(dict(
        type='ZoomDetDataPreprocessor', enabled=enabled,
        box_transform='exact', **cfg))
    if enabled:
        with pytest.raises(RuntimeError, match='BoxWarpHook'):
            pre(multi_branch_data(), training=True)
        zoomdet_mm.attach(Holder(pre))
    data = multi_branch_data()
    want = want_pre(copy.deepcopy(data), training=True)
    got = pre(copy.deepcopy(data), training=True)
    for name in data['inputs']:
        assert_same({k: got[k][name] for k in got},
                    {k: want[k][name] for k in want}, exact=not enabled)
    assert got['inputs']['unsup_student'].shape == (2, 3, 704, 704)
    single = demo([(3, 224, 224)])
    assert_same(pre(single()), want_pre(single()), exact=not enabled)


# ----------------------------------------------------------------------
# guards that check the fact
# ----------------------------------------------------------------------
def test_a_removed_hook_is_noticed():
    pre = MODELS.build(dict(type='ZoomDetDataPreprocessor'))
    holder = Holder(pre)
    handle = zoomdet_mm.attach(holder)
    assert pre.hook_attached
    handle.remove()
    assert not pre.hook_attached
    for training in (False, True):
        with pytest.raises(RuntimeError, match='BoxWarpHook'):
            pre(demo([(3, 32, 32)])(), training)
    zoomdet_mm.attach(holder)
    holder._forward_hooks.clear()
    assert not pre.hook_attached
    zoomdet_mm.attach(holder)
    assert pre.hook_attached and len(holder._forward_hooks) == 1


def test_a_sample_without_img_shape_gets_a_clear_error():
    pre = zoom()
    data = demo([(3, 32, 32), (3, 32, 32)])()
    data['data_samples'][1] = DetDataSample()
    with pytest.raises(ValueError, match=r"img_shape.*\[1\].*PackDetInputs"):
        pre(data, False)
    with pytest.raises(ValueError, match='img_shape'):
        pre({'inputs': data['inputs']}, False)


def test_deterministic_mode_on_cuda_fails_before_the_step():
    pre = zoom()
    before = (torch.are_deterministic_algorithms_enabled(),
              torch.is_deterministic_algorithms_warn_only_enabled())
    try:
        torch.use_deterministic_algorithms(True)
        with pytest.raises(RuntimeError, match='detection_grad=False'):
            pre.check_deterministic(torch.device('cuda'))
        pre.check_deterministic(torch.device('cpu'))  # deterministic
        pre.detection_grad = False
        pre.check_deterministic(torch.device('cuda'))
        pre.detection_grad = True
        torch.use_deterministic_algorithms(True, warn_only=True)
        pre.check_deterministic(torch.device('cuda'))
    finally:
        torch.use_deterministic_algorithms(before[0], warn_only=before[1])


def test_a_copied_or_pickled_preprocessor_keeps_working():
    import pickle
    pre = MODELS.build(dict(type='ZoomDetDataPreprocessor'))
    holder = Holder(pre)
    zoomdet_mm.attach(holder)
    copied = copy.deepcopy(holder)  # e.g. an EMA model
    assert copied.data_preprocessor.hook_attached
    zoomdet_mm.detach(holder)  # the copy is bound to its own hook
    assert copied.data_preprocessor.hook_attached and not pre.hook_attached
    zoomdet_mm.attach(holder)
    restored = pickle.loads(pickle.dumps(holder))
    assert not restored.data_preprocessor.hook_attached
    zoomdet_mm.attach(restored)
    assert restored.data_preprocessor.hook_attached
