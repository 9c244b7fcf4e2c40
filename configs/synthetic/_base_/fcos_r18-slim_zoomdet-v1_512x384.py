# ZoomDet as it was first measured (until 2026-12-16): the offset network
# sees the frame's footprint means only, and the zoom loss has beta = 2.
# The rows trained on these settings are built on this file, so their
# configs (and the benchmark's cached runs) stay what was measured: the
# random-warp control, Saliency, FOVEA, LZU and ZoomDet-rb. ZoomDet's own
# config (../fcos_r18-slim_zoomdet_512x384_synthetic-drone.py) adds the
# footprint range to the offset input and beta = 1.
#
# ZoomDet on the synthetic drone benchmark: the uniform config, with the
# same 512 x 384 canvas sampled by the learned zoom from the full frame.
#
# Choices, each measured on the val split (seed 0, 600 iterations; uniform
# scores AP 22.2 / AP75 17.3 / AP_s 21.0 / AP_m 55.7 there; the commands
# and the whole table are in the README):
# - field='separable': the offset network's two channels are per-column and
#   per-row log sampling densities (ZoomGrid.from_axis_densities), so the
#   zoom can neither fold nor shear: a zoomed box is still a tight box. The
#   free offset field grows a bulge on every bright blob and scored AP 1.8.
# - detection_grad=False: the zoom loss alone trains the offset network.
#   With the detection loss back-propagated through the warp as well, its
#   noisy gradient keeps the field moving from step to step (AdamW takes a
#   step of about the learning rate whatever the gradient's size) and the
#   detector never learns to regress the boxes: the separable field with
#   it scored AP 3.0, without it AP 28.6 (AP75 22.6, AP_s 28.2, AP_m 57.1).
#   It also saves the backward pass through the warp and the stem.
# - offset_input='area' (the default): the offset network sees the frame
#   box-filtered 6x down, where a 4 px object is still a faint blob; point
#   sampling skips most of them.
# - OffsetNet: a quarter-width ResNet-18 stem + 2 stages (base_channels=16),
#   random init like the detector, on the canvas downsampled 2x.
# - box_transform='exact': 'nearest' snaps GT corners to canvas pixel
#   corners, a large error on boxes of 1-6 canvas pixels.
# - the zoom loss: custom values, neither preset: the paper's alpha = 2,
#   beta = 2, eps = 0.01, weight 1, but the mean over boxes (the 'paper'
#   preset's sum grows with the ~23 boxes per frame) and on small boxes
#   only (size_range, as the authors' code, whose alpha = 8 / beta = 3 /
#   weight 0.1, the 'authors' preset, was not tried here). Written out in
#   full: ZoomLoss()'s defaults are not a preset and may not stay these.
# - OffsetNet starts from random weights: the benchmark runs offline.
# - The offset network learns at the detector's rate (no lr_mult). With
#   exp() distances, val seed 0: lr x1 AP 27.9 / AP75 26.1 / AP_s 26.9 /
#   AP_m 64.9 / ZR_s 1.30, against lr x0.1 26.7 / 23.1 / 25.7 / 61.3 / 1.21.
# The field, detection_grad and lr_mult choices above were measured with
# the detector's old clamped box distances, whose regression died under a
# moving field (see _base_/fcos_r18-slim_p2.py): part of what they avoided
# was that failure. With exp() distances they still stand until re-measured
# (the README's val table says which rows were).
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
