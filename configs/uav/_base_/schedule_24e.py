# The paper's schedule (sec. 4.1): 24 epochs, SGD lr 0.01, momentum 0.9,
# weight decay 1e-4, lr x 0.1 after epochs 16 and 22 (mmdet's 2x steps),
# after mmdet's usual 500-iteration linear warm-up.
#
# lr 0.01 is for 8 images per iteration: 4 GPUs (the paper's) x 2 images
# (train_dataloader.batch_size = 2, uav_data.py; hence "4xb2" in the config
# names). The paper gives only "lr 0.01 on four GPUs"; 2 images per GPU is
# how mmdet's linear rule (lr 0.02 per 16 images) reads it, and what the
# authors' released configs set (batch_size=2, auto_scale_lr
# base_batch_size=8). On another number of GPUs pass --auto-scale-lr to
# mmdet's tools/train.py: lr x (GPUs x batch_size) / 8. 4 images per GPU
# at the same linear rule:
#   --cfg-options train_dataloader.batch_size=4 optim_wrapper.optimizer.lr=0.02
# (or train_dataloader.batch_size=4 with --auto-scale-lr).
train_cfg = dict(type='EpochBasedTrainLoop', max_epochs=24, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')

param_scheduler = [
    dict(type='LinearLR', start_factor=0.001, by_epoch=False, begin=0,
         end=500),
    dict(type='MultiStepLR', begin=0, end=24, by_epoch=True,
         milestones=[16, 22], gamma=0.1),
]
optim_wrapper = dict(
    type='OptimWrapper',
    optimizer=dict(type='SGD', lr=0.01, momentum=0.9, weight_decay=0.0001))
auto_scale_lr = dict(enable=False, base_batch_size=8)
