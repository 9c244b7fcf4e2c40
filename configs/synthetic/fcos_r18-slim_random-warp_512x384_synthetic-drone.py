# The control of the learned zoom on the synthetic drone benchmark: the
# ZoomDet config with its offset network replaced by random smooth offsets
# in training (about 11 source px, the GT moved by the same transform) and
# zero offsets at test. The detector thus trains on randomly warped
# canvases, a geometric augmentation, and predicts on the uniform resize:
# what ZoomDet scores beyond this row is the magnification's.
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(data_preprocessor=dict(
    offset_net=dict(_delete_=True, type='RandomOffsets', std=0.015,
                    cells=(3, 4)),
    field='offsets',  # RandomOffsets gives offsets, not densities
    # nothing to learn: the zoom ratios are still logged (the ZoomDet
    # config's custom zoom loss, on small boxes), but no loss term
    zoom_loss=dict(loss_weight=0.0)))
