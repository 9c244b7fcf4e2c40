"""The zoom loss, alone, teaches ZoomDet to magnify small objects.

A tiny RetinaNet trains 20 iterations through mmengine's Runner with
``detection_grad=False`` (only the zoom loss reaches the OffsetNet). Before
training the zoom is the uniform resize (ZR = 1.00 exactly); after it,
the validation mask ratio of the small boxes (``ZR_s`` of
``ZoomRatioMetric``: the share of canvas pixels that sample each box)
must exceed 1.05. A zoom that shrinks the objects, or barely moves,
fails; so does a zoom loss whose gradient points the wrong way.
"""
from mmengine.runner import Runner
from zoom_helpers import zoomdet_cfg

import zoomdet_mm  # noqa: F401  (registers the plugin's modules)

ITERS = 20
MARGIN = 1.05


def test_zoom_loss_alone_raises_the_small_boxes_zoom_ratio(tiny_coco,
                                                           tmp_path):
    # a narrow OffsetNet (the default trunk is most of the step's time);
    # the separable field cannot fold, where the free one, pushed by the
    # loss alone, folded onto ZR_s = 0 in 20 steps
    cfg = zoomdet_cfg('retinanet', tiny_coco, str(tmp_path),
                      detection_grad=False, field='separable',
                      offset_net=dict(type='OffsetNet', base_channels=16))
    cfg.train_cfg.update(max_iters=ITERS, val_begin=ITERS + 1,
                         val_interval=ITERS + 1)
    cfg.default_hooks.checkpoint.interval = ITERS + 1  # no checkpoint
    cfg.val_evaluator = dict(type='ZoomRatioMetric')
    runner = Runner.from_cfg(cfg)
    before = runner.val()
    assert before['zoom/ZR_s'] == 1.0 and before['zoom/ZRbox_s'] == 1.0
    runner.train()
    after = runner.val()
    assert after['zoom/ZR_s'] > MARGIN, after
    assert after['zoom/ZRbox_s'] > 1.0, after
