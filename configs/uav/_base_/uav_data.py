# Data pieces shared by the UAV datasets (paper sec. 4.1): the 800 x 1333
# canvas, the pipelines and the dataloaders; each dataset file adds its type,
# root, annotation files and evaluator.
#
# Batch: 2 images per GPU; the paper trains on 4 GPUs, so 4 x 2 = 8 images,
# the base_batch_size of auto_scale_lr (why 2: schedule_24e.py).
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

# The -hires ZoomDet configs: the canvas stays 800 x 1333, the zoom samples
# it from a source of up to twice that (ZoomResize, zoom_canvas_shape).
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

train_dataloader = dict(
    batch_size=2,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    batch_sampler=dict(type='AspectRatioBatchSampler'),
    dataset=dict(filter_cfg=dict(filter_empty_gt=True, min_size=32),
                 pipeline=train_pipeline, backend_args=backend_args))
val_dataloader = dict(
    batch_size=1,
    num_workers=2,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(test_mode=True, pipeline=test_pipeline,
                 backend_args=backend_args))
test_dataloader = val_dataloader
