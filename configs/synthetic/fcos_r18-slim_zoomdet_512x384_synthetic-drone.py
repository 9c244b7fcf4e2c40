# ZoomDet on the synthetic drone benchmark: the uniform config, with the
# same 512 x 384 canvas sampled by the learned zoom from the full frame.
#
# Its settings are those of ZoomDet as first measured (the base below: the
# separable field, the zoom loss alone training the offset network, the
# area input, OffsetNet's width, the exact GT transform, the loss's alpha
# and reduction, each with its reason and val numbers there), and two
# more, measured on val (seed 0, 600 iterations; the README's table has
# the commands and the rows with one knob each):
# - offset_input='area_range': beside each 6 x 6 footprint's mean the
#   offset network sees, per channel, its range (max - min), where a 4 px
#   object keeps its full contrast; it needs in_channels=6. With the mean
#   alone the network learnt little zoom in 600 iterations: ZR_s 1.29 on
#   val, where per-image densities optimised under the same loss reach
#   1.97.
# - zoom loss beta = 1: the paper's beta = 2 fades the gradient as a box
#   nears alpha, and the zoom stalled around 1.3.
# Together: AP 30.7 / AP75 29.3 / AP_s 30.1 / ZR_s 1.60 on val, against
# 28.9 / 26.0 / 28.0 / 1.29 for the base; the range costs a train step
# about 2-4 %.
# The offset network stays on the canvas downsampled 2x (the base's):
# cheaper ones, 4x or 8x down with upsampling blocks to the same 16 px
# cells, zoomed less on val (ZR_s 1.45-1.51) and saved 2 ms of 48 per
# image (README, "What the zoom costs").
_base_ = './_base_/fcos_r18-slim_zoomdet-v1_512x384.py'
model = dict(data_preprocessor=dict(
    offset_input='area_range',
    offset_net=dict(in_channels=6),
    zoom_loss=dict(beta=1.0)))
