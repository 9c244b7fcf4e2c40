# ZoomDet on the synthetic drone benchmark: the uniform config, with the
# same 512 x 384 canvas sampled by the learned zoom from the full frame.
#
# Choices (measured at seed 0, 600 iterations; see the README):
# - OffsetNet: a quarter-width ResNet-18 stem + 2 stages (base_channels=16),
#   random init like the detector, fed the uniform canvas downsampled 2x
#   (the paper's input). Fed the full canvas (downsample=1) its stride-8
#   field is fine enough to put a bulge on every blob, objects and look-
#   alikes alike: ZR_s 2.17 but AP 16.2 (uniform 22.2).
# - box_transform='exact': 'nearest' snaps GT corners to canvas pixel
#   corners, a large error on boxes of 1-6 canvas pixels.
# - the zoom loss on small boxes only (size_range, as the authors' code).
# - the offset network's lr is a tenth of the detector's: at 0.3x the zoom
#   is stronger (ZR_s 1.61) and AP lower (21.3 against 23.6).
_base_ = './fcos_r18-slim_uniform_512x384_synthetic-drone.py'
model = dict(data_preprocessor=dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', base_channels=16),
    zoom_loss=dict(type='ZoomLoss', size_range=(0, 32)),
    box_transform='exact',
    downsample=2.0))
custom_hooks = [dict(type='BoxWarpHook')]
train_dataloader = dict(dataset=dict(pipeline=_base_.zoom_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
test_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
optim_wrapper = dict(paramwise_cfg=dict(custom_keys={
    'data_preprocessor.offset_net': dict(lr_mult=0.1)}))
