# The paper's "FOVEA" comparison row (Thavamani et al., ICCV 2021) for the
# UAV configs: the learned non-separable KDE (LKDE) saliency of the boxes,
# jittered GT in training, the dataset-wide prior (KDE-SD) at test. The
# child sets zoom_generator.prior to its dataset's kde_prior (write it once
# with tools/analysis/kde_prior.py, see the dataset's _base_ file).
# The detector trains in the zoomed space with this project's box
# transform (FOVEA maps its predictions back and trains in the original
# space); the bandwidth and amplitude learn from the 'authors' zoom loss.
custom_hooks = [dict(type='BoxWarpHook')]
fovea_generator = dict(
    type='KDEGenerator',
    bandwidth=64.0,
    amplitude=1.0,
    learnable=True,
    lattice=(31, 51),
    fwhm=4.0,
    separable=False,
    jitter=0.1,
    test_saliency='prior')
fovea_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    zoom_generator=fovea_generator,
    zoom_loss=dict(type='ZoomLoss', preset='authors'))
