# The zoom each UAV yolov8_s_zoomdet config adds to its uniform twin: the
# paper's of ./zoomdet.py (zoomdet_paper_preprocessor: OffsetNet from
# ImageNet ResNet-18 weights, the 'authors' zoom loss preset) for mmyolo's
# detectors; no YOLO proxy has measured the settings the mmdet configs
# ship instead. As variables the child puts in place:
# a base may not define a key its sibling does, and the hook list must
# repeat mmyolo's own hooks (custom_hooks = [*_base_.custom_hooks,
# _base_.box_warp_hook]).
#
# ZoomDetYOLOv5DataPreprocessor is ZoomDetDataPreprocessor for mmyolo's
# collated training batches (yolov5_collate) and letterboxed test images
# (pad_param); it keeps the base's mean / std / bgr_to_rgb. 'mmdet.' names
# zoomdet_mm's components under mmyolo's default scope.
zoomdet_yolo_preprocessor = dict(
    type='mmdet.ZoomDetYOLOv5DataPreprocessor',
    offset_net=dict(
        type='OffsetNet',
        init_cfg=dict(type='Pretrained',
                      checkpoint='torchvision://resnet18')),
    zoom_loss=dict(type='ZoomLoss', preset='authors'))
box_warp_hook = dict(type='mmdet.BoxWarpHook')
zoom_ratio_metric = dict(type='mmdet.ZoomRatioMetric')
