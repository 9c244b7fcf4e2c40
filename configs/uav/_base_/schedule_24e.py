# The paper's schedule (sec. 4.1): 24 epochs, SGD lr 0.01, momentum 0.9,
# weight decay 1e-4, lr x 0.1 after epochs 16 and 22, mmdet's warm-up.
# lr 0.01 is for 8 images per iteration, 4 GPUs x 2 ("4xb2"): how mmdet's
# linear rule reads the paper's "four GPUs" and what the authors' configs
# set. Other GPU or batch counts: --auto-scale-lr (../README.md).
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
