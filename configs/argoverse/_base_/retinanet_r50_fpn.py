# RetinaNet R50-FPN (mmdet's model), the detector of the paper's Argoverse
# table (Table 4: "Following these works [FOVEA, LZU], RetinaNet is
# employed"), with Argoverse-HD's 8 classes, fine-tuned from mmdet's COCO
# RetinaNet R50-FPN 1x as the authors' released config (load_from); the
# COCO head's 80-class classifier does not fit the 8 classes and stays at
# its initialisation (mmengine warns of the size mismatch). The checkpoint
# is fetched when training starts, not when the config is parsed or the
# model built; offline, give a local copy of that file with
#   --cfg-options load_from=/path/to/retinanet_r50_fpn_1x_coco.pth
_base_ = [
    'mmdet::_base_/models/retinanet_r50_fpn.py', './schedule_12e.py',
    'mmdet::_base_/default_runtime.py'
]
model = dict(bbox_head=dict(num_classes=8))
load_from = ('https://download.openmmlab.com/mmdetection/v2.0/retinanet/'
             'retinanet_r50_fpn_1x_coco/'
             'retinanet_r50_fpn_1x_coco_20200130-c2398f9e.pth')
