# ZoomDet on the synthetic drone benchmark: the uniform config, with the
# same 512 x 384 canvas sampled by the learned zoom from the full frame.
#
# OffsetNet is a quarter-width ResNet-18 stem + 2 stages (base_channels=16,
# random init like the detector) fed the uniform canvas at full size
# (downsample=1: objects are 1-6 px there, and half that would leave the
# smallest invisible to it). Its lr is a tenth of the detector's: a zero-
# initialised last layer under AdamW otherwise overshoots the zoom in the
# first steps and folds the grid.
_base_ = './fcos_r18-slim_uniform_512x384_synthetic-drone.py'
model = dict(data_preprocessor=dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', base_channels=16),
    downsample=1.0))
custom_hooks = [dict(type='BoxWarpHook')]
train_dataloader = dict(dataset=dict(pipeline=_base_.zoom_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
test_dataloader = val_dataloader
optim_wrapper = dict(paramwise_cfg=dict(custom_keys={
    'data_preprocessor.offset_net': dict(lr_mult=0.1)}))
