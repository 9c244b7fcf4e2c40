# Faster R-CNN R50-FPN with ZoomDet on UAVDT: the uniform config plus the zoom
# of ../_base_/zoomdet.py (its zoomdet_preprocessor: the settings that train
# on the synthetic proxy, docs/detectors.md; OffsetNet from ImageNet
# ResNet-18 weights), with zoom ratios (ZR_s/m/l) beside COCO AP. The
# paper's own settings: the _zoomdet-paper_ twin.
_base_ = ['./faster-rcnn_r50_fpn_uniform_4xb2-24e_uavdt.py',
          '../_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
