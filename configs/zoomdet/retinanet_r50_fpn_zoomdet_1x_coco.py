# RetinaNet R50-FPN with ZoomDet on COCO-format data: mmdet's config plus
# the zoom of ../uav/_base_/zoomdet.py, as (and for the reasons in)
# faster-rcnn_r50_fpn_zoomdet_1x_coco.py.
_base_ = ['mmdet::retinanet/retinanet_r50_fpn_1x_coco.py',
          '../uav/_base_/zoomdet.py']
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
