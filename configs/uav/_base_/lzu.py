# LZU (Thavamani et al., CVPR 2023) for the UAV configs: the Saliency row's
# learned zoom on the image, the backbone on the zoomed canvas, its feature
# levels unzoomed to the uniform layout by the exact inverse of the grid
# (LZUBackbone, which the child wraps around its detector's backbone); the
# neck, the head, the GT and the predictions stay in the uniform space.
_base_ = './saliency.py'
lzu_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    zoom_generator=_base_.saliency_generator,
    zoom_loss=dict(type='ZoomLoss', preset='authors'),
    box_space='uniform')
