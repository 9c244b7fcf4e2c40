# Faster R-CNN R50-FPN with ZoomDet on COCO-format data: mmdet's config plus
# the zoom of ../uav/_base_/zoomdet.py (zoomdet_preprocessor: the settings
# that train on the synthetic proxy with FCOS, Faster R-CNN and RetinaNet,
# where the paper's collapse, docs/detectors.md; OffsetNet from torchvision's
# ImageNet ResNet-18, fetched when training initialises the weights, never
# when the config is parsed or built). The paper's own settings (free
# offsets, the 'authors' zoom loss) are one line away:
# model = dict(data_preprocessor=_base_.zoomdet_paper_preprocessor).
_base_ = ['mmdet::faster_rcnn/faster-rcnn_r50_fpn_1x_coco.py',
          '../uav/_base_/zoomdet.py']
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
model = dict(data_preprocessor=_base_.zoomdet_preprocessor)
