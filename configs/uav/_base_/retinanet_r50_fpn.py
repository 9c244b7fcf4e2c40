# RetinaNet R50-FPN (mmdet's model) on the paper's 24-epoch schedule.
# Anchors more than half inside an ignored region are ignored (see
# faster-rcnn_r50_fpn.py and ../README.md).
_base_ = [
    'mmdet::_base_/models/retinanet_r50_fpn.py', './schedule_24e.py',
    'mmdet::_base_/default_runtime.py'
]
model = dict(
    train_cfg=dict(assigner=dict(ignore_iof_thr=0.5)),
    # VisDrone's budget of 500 detections per image (DenseCocoMetric);
    # COCO's AP at 100 reads the best 100 of them
    test_cfg=dict(max_per_img=500))
