# Faster R-CNN R50-FPN on DIOR: the uniform baseline (800 x 800 images on
# the 800 x 1333 canvas, so unresized) of the _zoomdet_ config beside it;
# the paper's Table 5, row "Faster R-CNN / Baseline" (21.2 AP), in its UAV
# setting (../uav/_base_/faster-rcnn_r50_fpn.py: 24 epochs, SGD lr 0.01
# for 4 GPUs x 2 images, ignore_iof_thr 0.5, 500 detections per image).
_base_ = ['../uav/_base_/faster-rcnn_r50_fpn.py', './_base_/dior.py']
model = dict(roi_head=dict(bbox_head=dict(num_classes=20)))
