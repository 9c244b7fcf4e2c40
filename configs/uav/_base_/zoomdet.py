# The zoom each UAV _zoomdet_ config adds to its _uniform_ twin. Included
# as a second base beside the uniform config, which defines `model`: a base
# may not define a key its sibling does, so the preprocessor is a variable
# the child puts in place (model = dict(data_preprocessor=...)).
#
# - OffsetNet: the paper's ResNet-18 stem + 2 stages, its trunk starting
#   from torchvision's ImageNet ResNet-18, as in the authors' code
#   (torchvision.models.resnet18(pretrained=True)) and as the detector's
#   ResNet-50 starts from torchvision://resnet50. Fetched when training
#   initialises the weights (not when the config is parsed or the model
#   built); offline, point it at a local copy with --cfg-options
#   model.data_preprocessor.offset_net.init_cfg.checkpoint=/path/r18.pth
# - zoom loss: the 'authors' preset (alpha 8, beta 3, eps 2, mean over the
#   small boxes, weight 0.1; ZOOM_LOSS_PRESETS in zoomdet_mm/models/
#   losses/zoom_loss.py): the released code that produced the paper's UAV tables.
#   The 'paper' preset (eq. 10 as written: a sum over every box, weight 1)
#   grows with the box count; VisDrone has about 50 boxes per image.
custom_hooks = [dict(type='BoxWarpHook')]
zoomdet_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(
        type='OffsetNet',
        init_cfg=dict(type='Pretrained',
                      checkpoint='torchvision://resnet18')),
    zoom_loss=dict(type='ZoomLoss', preset='authors'))
