# RetinaNet R50-FPN with ZoomDet on COCO-format data: OffsetNet from
# ImageNet ResNet-18 weights and the 'authors' zoom loss preset, as (and
# for the reasons in) faster-rcnn_r50_fpn_zoomdet_1x_coco.py.
_base_ = 'mmdet::retinanet/retinanet_r50_fpn_1x_coco.py'

custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
model = dict(data_preprocessor=dict(
    type='ZoomDetDataPreprocessor',
    offset_net=dict(type='OffsetNet', init_cfg=dict(
        type='Pretrained', checkpoint='torchvision://resnet18')),
    zoom_loss=dict(type='ZoomLoss', preset='authors')))
custom_hooks = [dict(type='BoxWarpHook')]
