# Data pieces shared by the UAV datasets (paper sec. 4.1): the 800 x 1333
# canvas and its pipelines (../../_base_/zoom_pipelines.py) and the
# dataloaders; each dataset file adds its type, root, annotation files and
# evaluator. Batch: 2 images per GPU on the paper's 4 GPUs (schedule_24e.py).
_base_ = '../../_base_/zoom_pipelines.py'

train_dataloader = dict(
    batch_size=2,
    num_workers=4,
    persistent_workers=True,
    sampler=dict(type='DefaultSampler', shuffle=True),
    batch_sampler=dict(type='AspectRatioBatchSampler'),
    dataset=dict(filter_cfg=dict(filter_empty_gt=True, min_size=32),
                 pipeline=_base_.train_pipeline,
                 backend_args=_base_.backend_args))
val_dataloader = dict(
    batch_size=1,
    num_workers=2,
    persistent_workers=True,
    drop_last=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(test_mode=True, pipeline=_base_.test_pipeline,
                 backend_args=_base_.backend_args))
test_dataloader = val_dataloader
