# RetinaNet R50-FPN on Argoverse-HD: the uniform baseline (plain resize to
# the 960 x 600 canvas) of the _zoomdet_ and _zoomdet-hires_ configs beside
# it; the paper's Table 4, row "Argo / Uniform" (22.6 AP).
_base_ = ['./_base_/retinanet_r50_fpn.py', './_base_/argoverse_hd.py']
