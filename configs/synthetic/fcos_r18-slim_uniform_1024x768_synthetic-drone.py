# The uniform reference at twice the canvas side (4x the pixels): the same
# detector on a 1024 x 768 resize of each 1536 x 1152 frame, where most
# objects are 2-12 px. What the zoom should recover at the 512 x 384 cost.
_base_ = './fcos_r18-slim_uniform_512x384_synthetic-drone.py'
canvas_scale = (1024, 768)
train_dataloader = dict(dataset=dict(pipeline=[
    dict(type='LoadImageFromFile'),
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='Resize', scale=canvas_scale, keep_ratio=True),
    dict(type='RandomFlip', prob=0.5),
    dict(type='PackDetInputs'),
]))
_test_pipeline = [
    dict(type='LoadImageFromFile'),
    dict(type='Resize', scale=canvas_scale, keep_ratio=True),
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='PackDetInputs',
         meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                    'scale_factor')),
]
val_dataloader = dict(dataset=dict(pipeline=_test_pipeline))
test_dataloader = dict(dataset=dict(pipeline=_test_pipeline))
