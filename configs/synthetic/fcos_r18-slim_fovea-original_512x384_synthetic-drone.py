# FOVEA as its authors train it (Thavamani et al., ICCV 2021): the learned
# non-separable KDE zoom of the fovea-lkde row, but the detector trains in
# the original (here: the uniform canvas's) space. The GT never moves
# (box_space='uniform'); FoveaFCOSHead maps its points to the uniform
# canvas before the assignment and its predicted boxes before the GIoU loss
# and before NMS. The bandwidth and amplitude learn from the detection loss
# alone, through the warped image and through that map (detection_grad,
# no zoom loss term: FOVEA has none; the zoom ratios are still logged).
_base_ = './fcos_r18-slim_fovea-lkde_512x384_synthetic-drone.py'
model = dict(
    data_preprocessor=dict(box_space='uniform', detection_grad=True,
                           zoom_loss=dict(loss_weight=0.0)),
    bbox_head=dict(type='FoveaFCOSHead'))
