# mmdet's detection pipelines on the detector's canvas, and their -hires
# ZoomDet twins, whose ZoomResize keeps a source of up to twice the canvas
# for the zoom to sample. Set for the UAV canvas; a dataset with another
# canvas swaps the resizes (../argoverse/_base_/argoverse_hd.py).
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
backend_args = None
canvas_scale = (1333, 800)  # (w, h) of mmdet's Resize: the detector input

train_pipeline = [
    dict(type='LoadImageFromFile', backend_args=backend_args),
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='Resize', scale=canvas_scale, keep_ratio=True),
    dict(type='RandomFlip', prob=0.5),
    dict(type='PackDetInputs'),
]
test_pipeline = [  # mmdet's order: annotations after the resize
    dict(type='LoadImageFromFile', backend_args=backend_args),
    dict(type='Resize', scale=canvas_scale, keep_ratio=True),
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='PackDetInputs',
         meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                    'scale_factor')),
]

# PackDetInputs fails on a meta key no transform set: ZoomResize sets
# zoom_canvas_shape, RandomFlip (training only) flip and flip_direction.
zoom_resize = dict(type='ZoomResize', scale=canvas_scale,
                   max_source_scale=(2 * canvas_scale[0], 2 * canvas_scale[1]),
                   keep_ratio=True)
hires_train_pipeline = [
    dict(type='LoadImageFromFile', backend_args=backend_args),
    dict(type='LoadAnnotations', with_bbox=True),
    zoom_resize,
    dict(type='RandomFlip', prob=0.5),
    dict(type='PackDetInputs',
         meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                    'scale_factor', 'flip', 'flip_direction',
                    'zoom_canvas_shape')),
]
hires_test_pipeline = [
    dict(type='LoadImageFromFile', backend_args=backend_args),
    zoom_resize,
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='PackDetInputs',
         meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                    'scale_factor', 'zoom_canvas_shape')),
]
