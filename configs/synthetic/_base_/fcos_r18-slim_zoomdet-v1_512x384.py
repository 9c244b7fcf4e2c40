# ZoomDet's first settings: the uniform config, with the same 512 x 384
# canvas sampled by the learned zoom from the full frame; the offset network
# sees the footprint means only, and the zoom loss has beta = 2. The rows
# measured on these settings (random-warp, Saliency, FOVEA, LZU, ZoomDet-rb)
# are built on this file so that they stay what was measured; ZoomDet's own
# config adds the footprint range and beta = 1. The val runs behind each
# choice: docs/notes/2026-12-16-synthetic-config-choices.md.
# - field='separable': per-column and per-row densities, so the zoom can
#   neither fold nor shear and a zoomed box is still a tight box.
# - detection_grad=False: the zoom loss alone trains the offset network; the
#   detection loss through the warp kept the field from settling.
# - offset_input='area' (the default): box-filtered, a 4 px object is still
#   a faint blob; point sampling skips most of them.
# - OffsetNet: a quarter-width ResNet-18 stem + 2 stages, random init like
#   the detector (the benchmark runs offline), on the canvas downsampled 2x,
#   learning at the detector's rate.
# - box_transform='exact': 'nearest' snaps GT corners to canvas pixel
#   corners, a large error on boxes of 1-6 canvas pixels.
# - the zoom loss: the paper's alpha, beta, eps and weight, but the mean over
#   the small boxes (the 'paper' preset's sum grows with the box count);
#   written out in full, since ZoomLoss()'s defaults are not a preset.
_base_ = '../fcos_r18-slim_uniform_512x384_synthetic-drone.py'
model = dict(data_preprocessor=dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', base_channels=16),
    zoom_loss=dict(type='ZoomLoss', alpha=2.0, beta=2.0, eps=1e-2,
                   loss_weight=1.0, reduction='mean', size_range=(0, 32)),
    field='separable',
    detection_grad=False,
    box_transform='exact',
    downsample=2.0))
custom_hooks = [dict(type='BoxWarpHook')]
train_dataloader = dict(dataset=dict(pipeline=_base_.zoom_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
test_dataloader = dict(dataset=dict(pipeline=_base_.zoom_test_pipeline))
tta_pipeline = _base_.zoom_tta_pipeline
