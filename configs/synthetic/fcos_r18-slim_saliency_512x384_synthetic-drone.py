# The paper's "Saliency" row (Recasens et al., ECCV 2018) on the synthetic
# drone benchmark: the ZoomDet config with its offset field replaced by a
# learned saliency map and the Gaussian attraction. Everything else is
# ZoomDet's: the same trunk (OffsetNet, one output channel, zero last conv,
# so training starts uniform), the same zoom loss on the GT boxes' zoom
# ratios, the same box transform for the GT and the predictions. Only the
# parametrisation of the grid differs, as in the paper's Tables 1-2.
# - lattice 31 x 51 (rows x columns): FOVEA's grid for a 3:5-ish frame;
#   a node per ~10 canvas pixels.
# - fwhm 13 lattice cells: Recasens' kernel for a 31-node grid.
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(data_preprocessor=dict(
    offset_net=None,
    field=None,
    zoom_generator=dict(
        type='SaliencyGenerator',
        saliency_net=dict(type='OffsetNet', base_channels=16,
                          out_channels=1),
        lattice=(31, 51),
        fwhm=13.0,
        separable=False)))
