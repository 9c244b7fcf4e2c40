# ZoomDet sampling its canvas (800 x 1333) from a source of up to
# 1600 x 2666 (ZoomResize), so magnified regions show real detail, as in the
# authors' code. The uniform twin is faster-rcnn_r50_fpn_uniform_1x_coco.py
# (a plain resize to the same canvas: same detector input size). OffsetNet
# and zoom loss as faster-rcnn_r50_fpn_zoomdet_1x_coco.py.
_base_ = './faster-rcnn_r50_fpn_zoomdet_1x_coco.py'

# Each split packs the keys its own transforms set: RandomFlip (training
# only) sets flip / flip_direction, and PackDetInputs fails on a meta key
# no transform set.
zoom_meta_keys = ('img_id', 'img_path', 'ori_shape', 'img_shape',
                  'scale_factor', 'zoom_canvas_shape')
zoom_train_meta_keys = zoom_meta_keys + ('flip', 'flip_direction')
zoom_resize = dict(type='ZoomResize', scale=(1333, 800),
                   max_source_scale=(2666, 1600), keep_ratio=True)
train_pipeline = [
    dict(type='LoadImageFromFile', backend_args=None),
    dict(type='LoadAnnotations', with_bbox=True),
    zoom_resize,
    dict(type='RandomFlip', prob=0.5),
    dict(type='PackDetInputs', meta_keys=zoom_train_meta_keys),
]
test_pipeline = [
    dict(type='LoadImageFromFile', backend_args=None),
    zoom_resize,
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='PackDetInputs', meta_keys=zoom_meta_keys),
]
train_dataloader = dict(dataset=dict(pipeline=train_pipeline))
val_dataloader = dict(dataset=dict(pipeline=test_pipeline))
test_dataloader = val_dataloader
