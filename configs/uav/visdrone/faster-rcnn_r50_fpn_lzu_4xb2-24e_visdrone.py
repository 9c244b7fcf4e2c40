# Faster R-CNN R50-FPN with LZU on VisDrone2019-DET: the uniform config's
# detector with its backbone wrapped in LZUBackbone (features unzoomed to the
# uniform layout) and the zoom of ../_base_/lzu.py; boxes never leave the
# uniform space, so no zoom ratios are reported.
_base_ = ['./faster-rcnn_r50_fpn_uniform_4xb2-24e_visdrone.py',
          '../_base_/lzu.py']
model = dict(
    data_preprocessor=_base_.lzu_preprocessor,
    backbone=dict(_delete_=True, type='LZUBackbone',
                  backbone=_base_.model.backbone))
