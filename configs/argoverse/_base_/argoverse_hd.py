# Argoverse-HD (Li et al., ECCV 2020; frames of Argoverse 1.1, Chang et al.,
# CVPR 2019), the paper's autonomous-driving set (Table 4, "Argo"): 1920 x
# 1200 front-camera frames, 8 classes, trained on train, evaluated on val
# (the test split has no released annotations). Under data_root, as
# released (Argoverse-HD.zip unzipped beside Argoverse 1.1):
#   Argoverse-1.1/tracking/{train,val}/<sequence>/ring_front_center/*.jpg
#   Argoverse-HD/annotations/train.json  Argoverse-HD/annotations/val.json
# ArgoverseHDDataset finds each image through the json's seq_dirs / sid /
# name (CocoDataset reads file_name only). Move it with ARGOVERSE_ROOT=/path/
# (ending in '/') or the --cfg-options keys of README.md.
#
# Canvas: 960 x 600, as the authors' released Argoverse config
# (FixShapeResize 960 x 600; at Argoverse's 1.6 aspect ratio that is this
# keep-ratio Resize), the 0.5x scale of FOVEA and LZU, the works this table
# follows ("Following these works, RetinaNet is employed"). The paper's
# text gives no size for this table; its 800 x 1333 is the UAV setting.
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
backend_args = None
data_root = '{{$ARGOVERSE_ROOT:data/Argoverse/}}'
canvas_scale = (960, 600)  # (w, h) of mmdet's Resize: the detector input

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

# The -hires ZoomDet config: the canvas stays 960 x 600, the zoom samples it
# from a source of up to twice that, i.e. Argoverse's full 1920 x 1200
# frame (ZoomResize, zoom_canvas_shape), as FOVEA and LZU warp the
# full-resolution frame.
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

# 2 images per GPU on 4 GPUs (the paper's count): 8 images, the
# base_batch_size of auto_scale_lr (as the authors' Argoverse config)
train_dataloader = dict(
    batch_size=2,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    batch_sampler=dict(type='AspectRatioBatchSampler'),
    dataset=dict(
        type='ArgoverseHDDataset',
        data_root=data_root,
        ann_file='Argoverse-HD/annotations/train.json',
        data_prefix=dict(img='Argoverse-1.1/tracking/'),
        filter_cfg=dict(filter_empty_gt=True, min_size=32),
        pipeline=train_pipeline,
        backend_args=backend_args))
val_dataloader = dict(
    batch_size=1,
    num_workers=2,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(
        type='ArgoverseHDDataset',
        data_root=data_root,
        ann_file='Argoverse-HD/annotations/val.json',
        data_prefix=dict(img='Argoverse-1.1/tracking/'),
        test_mode=True,
        pipeline=test_pipeline,
        backend_args=backend_args))
test_dataloader = val_dataloader
# COCO's AP (Table 4 reports AP, AP50, AP75, APs/m/l)
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'Argoverse-HD/annotations/val.json',
                      backend_args=backend_args)]
test_evaluator = val_evaluator
