# FOVEA with a fixed KDE (no learned parameters): the fovea-lkde config
# with bandwidth and amplitude held. Nothing to learn: the zoom ratios are
# logged, but no zoom loss term.
_base_ = './fcos_r18-slim_fovea-lkde_512x384_synthetic-drone.py'
model = dict(data_preprocessor=dict(
    zoom_generator=dict(learnable=False),
    zoom_loss=dict(loss_weight=0.0)))
