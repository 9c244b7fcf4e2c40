# The zoom each synthetic _zoomdet_ config adds to its detector's _uniform_
# config (FCOS, Faster R-CNN, RetinaNet alike), the same 512 x 384 canvas
# sampled by the learned zoom from the full frame. Included as a second base
# beside the uniform config, which defines `model`: a base may not define a
# key its sibling does, so the preprocessors are variables the child puts in
# place (model = dict(data_preprocessor=...)), as configs/uav/_base_/zoomdet.py.
#
# zoomdet_preprocessor: the settings that won on val, one choice each
# (docs/notes/2026-12-16-synthetic-config-choices.md):
# - field='separable': per-column and per-row densities, so the zoom can
#   neither fold nor shear and a zoomed box is still a tight box.
# - detection_grad=False: the zoom loss alone trains the offset network; the
#   detection loss through the warp kept the field from settling.
# - offset_input='area_range': each footprint's mean and per-channel range
#   (in_channels=6), where a 4 px object keeps its full contrast; with the
#   mean alone the offset network learnt little zoom.
# - box_transform='exact': 'nearest' snaps GT corners to canvas pixel
#   corners, a large error on boxes of 1-6 canvas pixels.
# - the zoom loss: the paper's alpha, eps and weight, beta = 1 (beta = 2
#   fades the gradient as a box nears alpha) and the mean over the small
#   boxes (the 'paper' preset's sum grows with the box count).
# - OffsetNet: a quarter-width ResNet-18 stem + 2 stages, random init like
#   the detector (the benchmark runs offline), on the canvas downsampled 2x.
custom_hooks = [dict(type='BoxWarpHook')]
zoomdet_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', base_channels=16, in_channels=6),
    zoom_loss=dict(type='ZoomLoss', alpha=2.0, beta=1.0, eps=1e-2,
                   loss_weight=1.0, reduction='mean', size_range=(0, 32)),
    field='separable',
    detection_grad=False,
    offset_input='area_range',
    box_transform='exact',
    downsample=2.0)
# zoomdet_paper_preprocessor: the paper's method as the UAV configs ship it
# (configs/uav/_base_/zoomdet.py: ZoomDetDataPreprocessor's defaults and the
# 'authors' loss preset), at the proxy's scale: the free offset field, the
# detection loss through the warp, the mean-only input, the nearest GT
# transform. Only the OffsetNet's width and init are the proxy's (above).
zoomdet_paper_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', base_channels=16, in_channels=3),
    zoom_loss=dict(type='ZoomLoss', preset='authors'),
    field='offsets',
    detection_grad=True,
    offset_input='area',
    box_transform='nearest',
    downsample=2.0)
