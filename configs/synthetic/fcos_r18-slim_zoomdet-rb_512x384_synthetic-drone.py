# ZoomDet-rb (paper sec. 4.3, Table 7) on the synthetic drone benchmark:
# ZoomDet's first settings, with the zoom moved from the pixels to the
# features. The preprocessor resizes the full frame uniformly onto the same
# 512 x 384 canvas (zoom_on='features'); the detector's own backbone
# predicts the field from its stride-8 level (32 channels) through one
# zero-initialised 3 x 3 convolution, and every level it returns is
# resampled onto the zoomed canvas, where the GT moves with the same grid.
# Two departures from ZoomDet, chosen on val
# (docs/notes/2026-12-16-synthetic-config-choices.md):
# - backbone_offset_grad=False (FeatureZoomBackbone's default): through the
#   backbone the zoom loss reshaped the detector's own features.
# - detection_grad=True: the detection loss reaches the convolution too,
#   through the features' sampling positions.
# It cannot show a small object with more pixels than the uniform canvas
# has; it only spends the feature cells where the objects are.
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(
    data_preprocessor=dict(zoom_on='features', offset_net=None, field=None,
                           detection_grad=True),
    backbone=dict(_delete_=True, type='FeatureZoomBackbone',
                  in_channels=32, offset_level=1, field='separable',
                  backbone=_base_.model.backbone))
