# Faster R-CNN R50-FPN on VisDrone2019-DET: the uniform baseline (plain
# resize to the 800 x 1333 canvas) of the _zoomdet_ and _zoomdet-hires_
# configs beside it.
_base_ = ['../_base_/faster-rcnn_r50_fpn.py', '../_base_/visdrone.py']
model = dict(roi_head=dict(bbox_head=dict(num_classes=10)))
