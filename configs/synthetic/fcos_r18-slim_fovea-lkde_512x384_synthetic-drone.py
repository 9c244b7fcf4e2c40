# The paper's "FOVEA" row (Thavamani et al., ICCV 2021), learned
# non-separable KDE ("LKDE", the setting the ZoomDet paper compares with):
# the saliency is a Gaussian per box (variance bandwidth x box side) plus a
# uniform floor, attracted non-separably. Training: the jittered GT boxes;
# test: the dataset-wide prior (KDE-SD) of the training boxes, computed by
# tools/analysis/kde_prior.py (the benchmark writes it and sets
# zoom_generator.prior). Bandwidth and amplitude are learned by the same
# zoom loss as ZoomDet's.
# Departure from FOVEA: boxes move into the zoomed space and the detector
# trains there (this project's box transform), where FOVEA maps its
# predictions back and trains in the original space.
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(data_preprocessor=dict(
    offset_net=None,
    field=None,
    zoom_generator=dict(
        type='KDEGenerator',
        bandwidth=64.0,
        amplitude=1.0,
        learnable=True,
        lattice=(31, 51),
        fwhm=4.0,
        separable=False,
        jitter=0.1,
        test_saliency='prior',
        prior=None)))
