# The paper's ZoomDet as the UAV configs ship it (free offset field,
# detection gradient through the warp, mean-only input, nearest GT
# transform, the 'authors' zoom loss), with RetinaNet on the synthetic drone
# benchmark: the row that asks whether the paper's own settings train here
# (./_base_/zoomdet.py).
_base_ = ['./retinanet_r18-slim_uniform_512x384_synthetic-drone.py',
          './_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_paper_preprocessor)
train_dataloader = dict(dataset=dict(pipeline=_base_.zoom_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
test_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
tta_pipeline = _base_.zoom_tta_pipeline
