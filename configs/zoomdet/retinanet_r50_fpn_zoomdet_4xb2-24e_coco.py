# RetinaNet R50-FPN with ZoomDet on COCO 2017, the paper's COCO setting
# (Table 4, row "COCO / ZoomDet": 39.5 AP, ZR_s 1.15): the uniform config
# beside it (24 epochs, 800 x 1333, lr 0.01 for 4 x 2 images) plus the zoom
# of ../uav/_base_/zoomdet.py (OffsetNet from ImageNet ResNet-18 weights;
# the 'authors' zoom loss preset, the released code), with zoom ratios
# (ZR_s/m/l) beside COCO AP.
_base_ = ['./retinanet_r50_fpn_uniform_4xb2-24e_coco.py',
          '../uav/_base_/zoomdet.py']
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
val_evaluator = [_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
