# ZoomDet on the synthetic drone benchmark with FCOS: its uniform config,
# with the same 512 x 384 canvas sampled by the learned zoom from the full
# frame, on the settings that won on val (./_base_/zoomdet.py).
_base_ = ['./fcos_r18-slim_uniform_512x384_synthetic-drone.py',
          './_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
train_dataloader = dict(dataset=dict(pipeline=_base_.zoom_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
test_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
tta_pipeline = _base_.zoom_tta_pipeline
