# RetinaNet R50-FPN on COCO 2017 (train2017 / val2017), the paper's COCO
# setting: Table 4, row "COCO / Uniform" (39.0 AP), the uniform twin of
# retinanet_r50_fpn_zoomdet_4xb2-24e_coco.py. The paper names RetinaNet for
# this table and trains every model "for 24 epochs, SGD lr 0.01, momentum
# 0.9, weight decay 1e-4, on four GPUs" with an 800 x 1333 window (sec.
# 4.1): mmdet's 24-epoch RetinaNet (retinanet_r50_fpn_2x_coco.py: canvas
# 1333 x 800, lr x 0.1 after epochs 16 and 22, 500-iteration warm-up) with
# lr 0.01 for 4 GPUs x 2 images = 8 images, as the UAV configs
# (../uav/_base_/schedule_24e.py) and the authors' configs read it. mmdet's
# own RetinaNet runs lr 0.01 for 16 images (8 GPUs x 2): on 8 GPUs add
# --auto-scale-lr to keep the paper's lr per image, or set
# optim_wrapper.optimizer.lr=0.005 for mmdet's. The _1x_ configs beside
# this one keep mmdet's 12-epoch schedule unchanged.
_base_ = 'mmdet::retinanet/retinanet_r50_fpn_2x_coco.py'
train_dataloader = dict(batch_size=2)
optim_wrapper = dict(
    optimizer=dict(type='SGD', lr=0.01, momentum=0.9, weight_decay=0.0001))
auto_scale_lr = dict(enable=False, base_batch_size=8)
