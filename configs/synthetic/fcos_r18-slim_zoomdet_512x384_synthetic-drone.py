# ZoomDet on the synthetic drone benchmark: the uniform config, with the
# same 512 x 384 canvas sampled by the learned zoom from the full frame.
# ZoomDet's first settings (the base), plus two chosen on val
# (docs/notes/2026-12-16-synthetic-config-choices.md):
# - offset_input='area_range': beside each footprint's mean the offset
#   network sees its per-channel range, where a 4 px object keeps its full
#   contrast (so in_channels=6); with the mean alone it learnt little zoom.
# - zoom loss beta = 1: beta = 2 fades the gradient as a box nears alpha.
# Its zoom is ./_base_/zoomdet.py's zoomdet_preprocessor, which the Faster
# R-CNN and RetinaNet configs take (a test holds the two equal); it keeps
# this form so that the benchmark's cached FCOS runs keep their keys.
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(data_preprocessor=dict(
    offset_input='area_range',
    offset_net=dict(in_channels=6),
    zoom_loss=dict(beta=1.0)))
