# The zoom each UAV _zoomdet_ config adds to its _uniform_ twin. Included
# as a second base beside the uniform config, which defines `model`: a base
# may not define a key its sibling does, so the preprocessors are variables
# the child puts in place (model = dict(data_preprocessor=...)).
#
# zoomdet_preprocessor (the _zoomdet_ configs): the settings that train on
# the synthetic proxy with FCOS, Faster R-CNN and RetinaNet alike, where the
# paper's collapse (docs/detectors.md): a separable field (it cannot fold),
# the zoom loss alone training the offset network, each footprint's mean
# and range as its input, the exact GT transform, and the zoom loss with
# alpha 2, beta 1, averaged over the boxes under 32 x 32 px.
# zoomdet_paper_preprocessor (the _zoomdet-paper_ twins): the paper's
# method, ZoomDetDataPreprocessor's defaults (free offsets, the detection
# loss through the warp, the mean input, the nearest GT transform) and the
# 'authors' loss preset (alpha 8, beta 3, eps 2, weight 0.1: the released
# code behind the paper's UAV tables; ZOOM_LOSS_PRESETS in zoomdet_mm/
# models/losses/zoom_loss.py).
#
# OffsetNet: the paper's ResNet-18 stem + 2 stages, its trunk from
# torchvision's ImageNet ResNet-18, as in the authors' code and as the
# detector's ResNet-50 starts from torchvision://resnet50 (the 6-channel
# stem takes the ImageNet filters on the means, zeros on the ranges).
# Fetched when training initialises the weights (not when the config is
# parsed or the model built); offline, point it at a local copy with
# --cfg-options model.data_preprocessor.offset_net.init_cfg.checkpoint=/path/r18.pth
custom_hooks = [dict(type='BoxWarpHook')]
offset_net_trunk = dict(type='Pretrained', checkpoint='torchvision://resnet18')
zoomdet_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', in_channels=6,
                    init_cfg=offset_net_trunk),
    zoom_loss=dict(type='ZoomLoss', alpha=2.0, beta=1.0, eps=1e-2,
                   loss_weight=1.0, reduction='mean', size_range=(0, 32)),
    field='separable',
    detection_grad=False,
    offset_input='area_range',
    box_transform='exact')
zoomdet_paper_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', init_cfg=offset_net_trunk),
    zoom_loss=dict(type='ZoomLoss', preset='authors'))
