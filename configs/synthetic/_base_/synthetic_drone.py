# The synthetic drone dataset of tools/make_synthetic_drone.py (1536 x 1152
# frames, swimmer / boat / buoy, 4-80 px), seen by the detector on a
# 512 x 384 canvas: the uniform 3x downsample leaves most objects 1-6 px.
# Splits: val (annotations/val.json) for choosing settings, test
# (annotations/test.json, held out) for what a Runner's test() reports.
#
# data_root: SYNTHETIC_DRONE_ROOT=/path/ (ending in '/'), default
# data/synthetic_drone/ (where `make demo` generates it).
custom_imports = dict(imports=['zoomdet_mm'], allow_failed_imports=False)
dataset_type = 'SyntheticDroneDataset'
data_root = '{{$SYNTHETIC_DRONE_ROOT:data/synthetic_drone/}}'
backend_args = None
canvas_scale = (512, 384)  # (w, h) of mmdet's Resize: the detector input
source_scale = (1536, 1152)  # the full frame, kept for the zoom to sample

# The pipelines of ../../_base_/zoom_pipelines.py, spelled out: inheriting
# it would add its hires_* keys, and the benchmark keys its cached runs on
# the config's text.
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

# ZoomDet: the same canvas, sampled by the zoom from the full frame.
zoom_resize = dict(type='ZoomResize', scale=canvas_scale,
                   max_source_scale=source_scale, keep_ratio=True)
zoom_train_pipeline = [
    dict(type='LoadImageFromFile', backend_args=backend_args),
    dict(type='LoadAnnotations', with_bbox=True),
    zoom_resize,
    dict(type='RandomFlip', prob=0.5),
    dict(type='PackDetInputs',
         meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                    'scale_factor', 'flip', 'flip_direction',
                    'zoom_canvas_shape')),
]
zoom_test_pipeline = [
    dict(type='LoadImageFromFile', backend_args=backend_args),
    zoom_resize,
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='PackDetInputs',
         meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                    'scale_factor', 'zoom_canvas_shape')),
]
# mmdet's tools/test.py --tta: the image flipped and as it is. Its default
# tta_pipeline (for a config without one) would drop zoom_canvas_shape,
# which BoxWarpHook refuses: the canvas would silently be the source.
zoom_tta_pipeline = [
    dict(type='LoadImageFromFile', backend_args=backend_args),
    zoom_resize,
    dict(type='LoadAnnotations', with_bbox=True),
    dict(type='TestTimeAug', transforms=[
        [dict(type='RandomFlip', prob=1.0),
         dict(type='RandomFlip', prob=0.0)],
        [dict(type='PackDetInputs',
              meta_keys=('img_id', 'img_path', 'ori_shape', 'img_shape',
                         'scale_factor', 'flip', 'flip_direction',
                         'zoom_canvas_shape'))]]),
]

train_dataloader = dict(
    batch_size=4,
    num_workers=2,
    persistent_workers=True,
    sampler=dict(type='InfiniteSampler', shuffle=True),
    dataset=dict(type=dataset_type, data_root=data_root,
                 ann_file='annotations/train.json',
                 data_prefix=dict(img='train/'),
                 filter_cfg=dict(filter_empty_gt=True),
                 pipeline=train_pipeline, backend_args=backend_args))
val_dataloader = dict(
    batch_size=2,
    num_workers=2,
    persistent_workers=False,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(type=dataset_type, data_root=data_root,
                 ann_file='annotations/val.json',
                 data_prefix=dict(img='val/'), test_mode=True,
                 pipeline=test_pipeline, backend_args=backend_args))
test_dataloader = dict(
    batch_size=2,
    num_workers=2,
    persistent_workers=False,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(type=dataset_type, data_root=data_root,
                 ann_file='annotations/test.json',
                 data_prefix=dict(img='test/'), test_mode=True,
                 pipeline=test_pipeline, backend_args=backend_args))
# COCO's AP (100 detections, COCO's area ranges), the dense-scene AP of
# drone papers (500 detections, AI-TOD's very tiny / tiny / small / medium
# ranges in original-image pixels: most objects here are very tiny or
# tiny) and the zoom ratios.
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'annotations/val.json'),
                 dict(type='DenseCocoMetric',
                      ann_file=data_root + 'annotations/val.json'),
                 dict(type='ZoomRatioMetric')]
test_evaluator = [dict(type='CocoMetric', metric='bbox',
                       ann_file=data_root + 'annotations/test.json'),
                  dict(type='DenseCocoMetric',
                       ann_file=data_root + 'annotations/test.json'),
                  dict(type='ZoomRatioMetric')]
