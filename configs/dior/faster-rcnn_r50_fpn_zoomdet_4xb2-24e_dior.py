# Faster R-CNN R50-FPN with ZoomDet on DIOR: the uniform config plus the
# zoom of ../uav/_base_/zoomdet.py (zoomdet_preprocessor: the settings that
# train on the synthetic proxy, docs/detectors.md; OffsetNet from ImageNet
# ResNet-18 weights), with zoom ratios (ZR_s/m/l) beside COCO AP. The
# paper's Table 5 row "Faster R-CNN / ZoomDet" (22.8 AP, ZR_s 1.42) ran the
# paper's own settings: model = dict(data_preprocessor=
# _base_.zoomdet_paper_preprocessor).
_base_ = ['./faster-rcnn_r50_fpn_uniform_4xb2-24e_dior.py',
          '../uav/_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
