# SeaDronesSee object detection v2 (paper sec. 4.1): 8,930 train / 1,547 val
# images, 5 classes, evaluated on val (test labels are not released). Under
# data_root, as released (check a json with check_seadronessee.py):
#   images/train/  images/val/
#   annotations/instances_train.json  annotations/instances_val.json
# Move it with SEADRONESSEE_ROOT=/path/ (ending in '/') or the --cfg-options
# keys of ../README.md.
_base_ = './uav_data.py'
data_root = '{{$SEADRONESSEE_ROOT:data/seadronessee/}}'
# FOVEA's dataset-wide saliency (KDE-SD) of the training boxes, in the
# pixels of the 800 x 1333 resize, with _base_/fovea.py's KDE settings:
#   python tools/analysis/kde_prior.py <data_root>annotations/train.json \
#       <data_root>annotations/kde_prior_train.json --bandwidth 64 \
#       --amplitude 1 --lattice 31 51 --resize 1333 800
kde_prior = data_root + 'annotations/kde_prior_train.json'
train_dataloader = dict(dataset=dict(
    type='SeaDronesSeeDataset', data_root=data_root,
    ann_file='annotations/instances_train.json',
    data_prefix=dict(img='images/train/')))
val_dataloader = dict(dataset=dict(
    type='SeaDronesSeeDataset', data_root=data_root,
    ann_file='annotations/instances_val.json',
    data_prefix=dict(img='images/val/')))
test_dataloader = val_dataloader
# COCO's AP, then the dense-scene AP of drone papers (500 detections,
# AR@1/10/100/500, AI-TOD's very tiny / tiny / small / medium ranges)
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'annotations/instances_val.json'),
                 dict(type='DenseCocoMetric',
                      ann_file=data_root + 'annotations/instances_val.json')]
test_evaluator = val_evaluator
