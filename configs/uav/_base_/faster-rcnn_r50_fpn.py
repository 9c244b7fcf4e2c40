# Faster R-CNN R50-FPN (mmdet's model) on the paper's 24-epoch schedule.
# Ignored regions (VisDrone, UAVDT) reach the heads as ignored_instances:
# an anchor or proposal lying more than half (intersection over its own
# area) inside one is neither positive nor negative, the counterpart of
# COCOeval ignoring a detection inside a crowd box (see ../README.md).
_base_ = [
    'mmdet::_base_/models/faster-rcnn_r50_fpn.py', './schedule_24e.py',
    'mmdet::_base_/default_runtime.py'
]
model = dict(
    train_cfg=dict(
        rpn=dict(assigner=dict(ignore_iof_thr=0.5)),
        rcnn=dict(assigner=dict(ignore_iof_thr=0.5))),
    # VisDrone's budget of 500 detections per image (DenseCocoMetric);
    # COCO's AP at 100 reads the best 100 of them
    test_cfg=dict(rcnn=dict(max_per_img=500)))
