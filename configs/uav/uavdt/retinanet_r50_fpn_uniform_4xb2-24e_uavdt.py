# RetinaNet R50-FPN on UAVDT: the uniform baseline (plain resize to the 800 x
# 1333 canvas) of the _zoomdet_ and _zoomdet-hires_ configs beside it.
_base_ = ['../_base_/retinanet_r50_fpn.py', '../_base_/uavdt.py']
model = dict(bbox_head=dict(num_classes=3))
