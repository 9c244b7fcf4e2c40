# ZoomDet's synthetic config with the offset network's input (the footprint
# means and ranges of the full frame on the 256 x 192 generator input)
# computed in the data workers from the uint8 frame (PackZoomDetInputs)
# instead of in the main process from the float batch. The values are
# bitwise the same, so it trains and tests as ZoomDet's config does; only
# where the work runs differs. Its offset_input / downsample must be the
# preprocessor's (the preprocessor checks them).
_base_ = './fcos_r18-slim_zoomdet_512x384_synthetic-drone.py'
zoom_meta_keys = ('img_id', 'img_path', 'ori_shape', 'img_shape',
                  'scale_factor', 'flip', 'flip_direction',
                  'zoom_canvas_shape')
zoom_pack = dict(type='PackZoomDetInputs', offset_input='area_range',
                 downsample=2.0, meta_keys=zoom_meta_keys)
zoom_test_pack = dict(type='PackZoomDetInputs', offset_input='area_range',
                      downsample=2.0,
                      meta_keys=('img_id', 'img_path', 'ori_shape',
                                 'img_shape', 'scale_factor',
                                 'zoom_canvas_shape'))
train_dataloader = dict(dataset=dict(pipeline=[
    dict(type='LoadImageFromFile', backend_args=None),
    dict(type='LoadAnnotations', with_bbox=True),
    _base_.zoom_resize,
    dict(type='RandomFlip', prob=0.5),
    zoom_pack,
]))
zoom_test_pipeline = [
    dict(type='LoadImageFromFile', backend_args=None),
    _base_.zoom_resize,
    dict(type='LoadAnnotations', with_bbox=True),
    zoom_test_pack,
]
val_dataloader = dict(dataset=dict(pipeline=zoom_test_pipeline))
test_dataloader = dict(dataset=dict(pipeline=zoom_test_pipeline))
tta_pipeline = [
    dict(type='LoadImageFromFile', backend_args=None),
    _base_.zoom_resize,
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='TestTimeAug', transforms=[
        [dict(type='RandomFlip', prob=1.0),
         dict(type='RandomFlip', prob=0.0)],
        [zoom_pack]]),
]
