# RetinaNet R50-FPN with ZoomDet on COCO 2017 in the paper's COCO setting
# (24 epochs, 800 x 1333, lr 0.01 for 4 x 2 images, as the uniform config
# beside it) plus the zoom of ../uav/_base_/zoomdet.py (zoomdet_preprocessor:
# the settings that train on the synthetic proxy, docs/detectors.md;
# OffsetNet from ImageNet ResNet-18 weights), with zoom ratios (ZR_s/m/l)
# beside COCO AP. The paper's Table 4 row "COCO / ZoomDet" (39.5 AP, ZR_s
# 1.15) ran its own settings: model = dict(data_preprocessor=
# _base_.zoomdet_paper_preprocessor).
_base_ = ['./retinanet_r50_fpn_uniform_4xb2-24e_coco.py',
          '../uav/_base_/zoomdet.py']
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
val_evaluator = [_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
