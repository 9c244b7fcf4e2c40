# LZU (Thavamani et al., CVPR 2023) on the synthetic drone benchmark: zoom
# the image, run the backbone on the zoomed canvas, then unzoom every
# feature level back to the uniform layout through the exact inverse of
# the grid (LZUBackbone). The neck and the head work in the uniform space,
# so the GT and the predictions never move (box_space='uniform').
# The zoom is the Saliency row's (a learned saliency and the attraction,
# trained by the same zoom loss on the GT boxes' zoom ratios): LZU's paper
# uses a fixed dataset saliency for 2D detection, which on this data,
# whose objects lie anywhere, is close to uniform.
_base_ = './fcos_r18-slim_saliency_512x384_synthetic-drone.py'
model = dict(
    data_preprocessor=dict(box_space='uniform'),
    backbone=dict(_delete_=True, type='LZUBackbone',
                  backbone=_base_.model.backbone))
