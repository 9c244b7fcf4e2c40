# RetinaNet R50-FPN with FOVEA's learned KDE zoom on UAVDT: the uniform config
# plus ../_base_/fovea.py; at test the dataset prior (kde_prior of
# ../_base_/uavdt.py, written by tools/analysis/kde_prior.py).
_base_ = ['./retinanet_r50_fpn_uniform_4xb2-24e_uavdt.py',
          '../_base_/fovea.py']
fovea = _base_.fovea_preprocessor
model = dict(data_preprocessor=dict(
    fovea, zoom_generator=dict(fovea.zoom_generator, prior=_base_.kde_prior)))
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
