# The paper's "Saliency" comparison row (Recasens et al., ECCV 2018) for the
# UAV configs: ZoomDet's zoom (../_base_/zoomdet.py) with the offset field
# replaced by a learned saliency map and the Gaussian attraction; the same
# trunk (ImageNet ResNet-18 stem + 2 stages, one output channel), the same
# 'authors' zoom loss and box transform. A second base beside the uniform
# config, as zoomdet.py.
custom_hooks = [dict(type='BoxWarpHook')]
saliency_generator = dict(
    type='SaliencyGenerator',
    saliency_net=dict(
        type='OffsetNet', out_channels=1,
        init_cfg=dict(type='Pretrained',
                      checkpoint='torchvision://resnet18')),
    lattice=(31, 51),
    fwhm=13.0)
saliency_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    zoom_generator=saliency_generator,
    zoom_loss=dict(type='ZoomLoss', preset='authors'))
