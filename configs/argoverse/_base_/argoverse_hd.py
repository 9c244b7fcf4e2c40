# Argoverse-HD (Li et al., ECCV 2020; frames of Argoverse 1.1, Chang et al.,
# CVPR 2019), the paper's autonomous-driving set (Table 4, "Argo"): 1920 x
# 1200 front-camera frames, 8 classes, trained on train, evaluated on val
# (the test split has no released annotations). Under data_root, as
# released (Argoverse-HD.zip unzipped beside Argoverse 1.1):
#   Argoverse-1.1/tracking/{train,val}/<sequence>/ring_front_center/*.jpg
#   Argoverse-HD/annotations/train.json  Argoverse-HD/annotations/val.json
# ArgoverseHDDataset finds each image through the json's seq_dirs / sid /
# name (CocoDataset reads file_name only). Move it with ARGOVERSE_ROOT=/path/
# (ending in '/') or the --cfg-options keys of ../README.md.
#
# Canvas: 960 x 600, as the authors' released Argoverse config
# (FixShapeResize 960 x 600; at Argoverse's 1.6 aspect ratio that is this
# keep-ratio Resize), the 0.5x scale of FOVEA and LZU, the works this table
# follows ("Following these works, RetinaNet is employed"). The paper's
# text gives no size for this table; its 800 x 1333 is the UAV setting.
_base_ = '../../_base_/zoom_pipelines.py'
data_root = '{{$ARGOVERSE_ROOT:data/Argoverse/}}'
canvas_scale = (960, 600)  # (w, h) of mmdet's Resize: the detector input

# The shared pipelines on this canvas. The -hires config's source, twice
# the canvas, is Argoverse's full 1920 x 1200 frame, as FOVEA and LZU warp
# the full-resolution frame.
train_pipeline = [dict(t, scale=canvas_scale) if t['type'] == 'Resize' else t
                  for t in _base_.train_pipeline]
test_pipeline = [dict(t, scale=canvas_scale) if t['type'] == 'Resize' else t
                 for t in _base_.test_pipeline]
zoom_resize = dict(_base_.zoom_resize, scale=canvas_scale,
                   max_source_scale=(2 * canvas_scale[0], 2 * canvas_scale[1]))
hires_train_pipeline = [zoom_resize if t['type'] == 'ZoomResize' else t
                        for t in _base_.hires_train_pipeline]
hires_test_pipeline = [zoom_resize if t['type'] == 'ZoomResize' else t
                       for t in _base_.hires_test_pipeline]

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
        backend_args=_base_.backend_args))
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
        backend_args=_base_.backend_args))
test_dataloader = val_dataloader
# COCO's AP (Table 4 reports AP, AP50, AP75, APs/m/l)
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'Argoverse-HD/annotations/val.json',
                      backend_args=_base_.backend_args)]
test_evaluator = val_evaluator
