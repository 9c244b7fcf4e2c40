# The _zoomdet_ config beside this one, sampling its 960 x 600 canvas from a
# source of up to 1920 x 1200 (ZoomResize): Argoverse's full frame, as
# FOVEA and LZU warp it, so magnified regions show real detail; the
# detector input size stays that of the uniform baseline. OffsetNet and
# zoom loss as that config's.
_base_ = './retinanet_r50_fpn_zoomdet_4xb2-12e_argoverse-hd.py'
train_dataloader = dict(dataset=dict(pipeline=_base_.hires_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.hires_test_pipeline))
test_dataloader = val_dataloader
