# RetinaNet R50-FPN on DIOR: the uniform baseline (800 x 800 images on the
# 800 x 1333 canvas, so unresized) of the _zoomdet_ config beside it, in
# the paper's UAV setting (../uav/_base_/retinanet_r50_fpn.py: 24 epochs,
# SGD lr 0.01 for 4 GPUs x 2 images, ignore_iof_thr 0.5, 500 detections
# per image). Not a row of the paper: its DIOR table (Table 5) runs Faster
# R-CNN and YOLOv8; this is the one-stage counterpart of the Faster R-CNN
# configs beside it, as in configs/uav.
_base_ = ['../uav/_base_/retinanet_r50_fpn.py', './_base_/dior.py']
model = dict(bbox_head=dict(num_classes=20))
