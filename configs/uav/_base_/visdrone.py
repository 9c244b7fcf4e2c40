# VisDrone2019-DET (paper sec. 4.1): 6,471 train / 548 val images of about
# 2000 x 1500, 10 classes, evaluated on val. Under data_root:
#   VisDrone2019-DET-train/images/  VisDrone2019-DET-val/images/  (released)
#   annotations/train.json  annotations/val.json  (visdrone2coco.py --src
#       <data_root>/VisDrone2019-DET-<split> --out <data_root>/annotations/
#       <split>.json)
# Move it with VISDRONE_ROOT=/path/ (ending in '/') or the --cfg-options keys
# of ../README.md.
_base_ = './uav_data.py'
data_root = '{{$VISDRONE_ROOT:data/VisDrone2019-DET/}}'
# FOVEA's dataset-wide saliency (KDE-SD) of the training boxes, in the
# pixels of the 800 x 1333 resize, with _base_/fovea.py's KDE settings:
#   python tools/analysis/kde_prior.py <data_root>annotations/train.json \
#       <data_root>annotations/kde_prior_train.json --bandwidth 64 \
#       --amplitude 1 --lattice 31 51 --resize 1333 800
kde_prior = data_root + 'annotations/kde_prior_train.json'
train_dataloader = dict(dataset=dict(
    type='VisDroneDataset', data_root=data_root,
    ann_file='annotations/train.json',
    data_prefix=dict(img='VisDrone2019-DET-train/images/')))
val_dataloader = dict(dataset=dict(
    type='VisDroneDataset', data_root=data_root,
    ann_file='annotations/val.json',
    data_prefix=dict(img='VisDrone2019-DET-val/images/')))
test_dataloader = val_dataloader
# COCO's AP, then the dense-scene AP of drone papers (500 detections,
# AR@1/10/100/500, AI-TOD's very tiny / tiny / small / medium ranges)
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'annotations/val.json'),
                 dict(type='DenseCocoMetric',
                      ann_file=data_root + 'annotations/val.json')]
test_evaluator = val_evaluator
