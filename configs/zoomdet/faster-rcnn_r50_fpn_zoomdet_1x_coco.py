# Faster R-CNN R50-FPN with ZoomDet on COCO-format data: mmdet's config plus
# the zoom. The first three statements below the base are the whole
# override; offset_net and zoom_loss spell out this config's choices:
# - OffsetNet (the paper's ResNet-18 stem + 2 stages) from torchvision's
#   ImageNet ResNet-18, as in the authors' code and as the detector's
#   ResNet-50 starts from torchvision://resnet50; fetched when training
#   initialises the weights, never when the config is parsed or built.
# - the 'authors' zoom loss preset (alpha 8, beta 3, eps 2, mean over small
#   boxes, weight 0.1; zoomdet_mm/models/losses/zoom_loss.py): the released code,
#   which the authors also ran on COCO. preset='paper' is eq. 10 as written
#   (a sum over every box, weight 1).
_base_ = 'mmdet::faster_rcnn/faster-rcnn_r50_fpn_1x_coco.py'

custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
model = dict(data_preprocessor=dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', init_cfg=dict(
        type='Pretrained', checkpoint='torchvision://resnet18')),
    zoom_loss=dict(type='ZoomLoss', preset='authors')))
custom_hooks = [dict(type='BoxWarpHook')]
