# The _zoomdet_ config beside this one, sampling its 800 x 1333 canvas from a
# source of up to 1600 x 2666 (ZoomResize), so magnified regions show real
# detail; the detector input size stays that of the uniform baseline.
# Its zoom settings are that config's.
_base_ = './retinanet_r50_fpn_zoomdet_4xb2-24e_uavdt.py'
train_dataloader = dict(dataset=dict(pipeline=_base_.hires_train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=_base_.hires_test_pipeline))
test_dataloader = val_dataloader
