# RetinaNet R50-FPN on COCO 2017, the paper's COCO setting (Table 4, row
# "COCO / Uniform"), the uniform twin of
# retinanet_r50_fpn_zoomdet_4xb2-24e_coco.py: mmdet's 24-epoch RetinaNet at
# the paper's lr 0.01 for 4 GPUs x 2 images, as the UAV configs
# (../uav/_base_/schedule_24e.py). On 8 GPUs add --auto-scale-lr to keep
# the paper's lr per image. The _1x_ configs keep mmdet's 12 epochs.
_base_ = 'mmdet::retinanet/retinanet_r50_fpn_2x_coco.py'
train_dataloader = dict(batch_size=2)
optim_wrapper = dict(
    optimizer=dict(type='SGD', lr=0.01, momentum=0.9, weight_decay=0.0001))
auto_scale_lr = dict(enable=False, base_batch_size=8)
