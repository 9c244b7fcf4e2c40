# RetinaNet R50-FPN with ZoomDet on DIOR: the uniform config plus the zoom
# of ../uav/_base_/zoomdet.py (zoomdet_preprocessor: the settings that train
# on the synthetic proxy, docs/detectors.md; OffsetNet from ImageNet
# ResNet-18 weights), with zoom ratios (ZR_s/m/l) beside COCO AP. Not a row
# of the paper (Table 5 runs Faster R-CNN and YOLOv8 on DIOR).
_base_ = ['./retinanet_r50_fpn_uniform_4xb2-24e_dior.py',
          '../uav/_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
