# RetinaNet R50-FPN with the Saliency zoom (Recasens et al.) on
# VisDrone2019-DET: the uniform config plus ../_base_/saliency.py, zoom ratios
# beside COCO AP.
_base_ = ['./retinanet_r50_fpn_uniform_4xb2-24e_visdrone.py',
          '../_base_/saliency.py']
model = dict(data_preprocessor=_base_.saliency_preprocessor)
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
