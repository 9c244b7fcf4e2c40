# ZoomDet-rb (paper sec. 4.6, Table 8) on the synthetic drone benchmark:
# ZoomDet's config, with the zoom moved from the pixels to the features.
# The preprocessor resizes the full frame uniformly onto the same 512 x 384
# canvas (zoom_on='features'); the detector's own backbone predicts the
# field from its stride-8 level (32 channels) through one zero-initialised
# 3 x 3 convolution (578 parameters), and every level it returns (strides
# 4, 8, 16) is resampled onto the zoomed canvas, where the GT moves with
# the same grid. Everything else is ZoomDet's (the separable field, the
# zoom loss, the exact box transform; a test checks that nothing else
# differs) but for two choices, measured on val (seed 0, 600 iterations;
# uniform AP 22.2 / AP_s 21.0 there):
# - backbone_offset_grad=False (FeatureZoomBackbone's default): the
#   offsets' losses train the convolution, not the backbone under it.
#   Through the backbone the zoom loss reshaped the detector's features:
#   AP 5.2 / AP_s 4.2, against 17.9 / 17.7 detached.
# - detection_grad=True: the detection loss reaches the convolution too,
#   through the features' sampling positions (ZoomDet keeps it off: its
#   field then never settles): AP 19.4 / AP_s 18.7 (ZR_s 1.20), against
#   17.9 / 17.7 (ZR_s 1.08) without; a zoom loss weight of 0.1 instead of
#   1: 18.3 / 17.6.
# What it cannot do: show a small object with more pixels than the uniform
# canvas has; it only spends the feature cells where the objects are.
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(
    data_preprocessor=dict(zoom_on='features', offset_net=None, field=None,
                           detection_grad=True),
    backbone=dict(_delete_=True, type='FeatureZoomBackbone',
                  in_channels=32, offset_level=1, field='separable',
                  backbone=_base_.model.backbone))
