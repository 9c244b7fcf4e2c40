# UAVDT Benchmark-M (paper sec. 4.1): about 1080 x 540, 3 classes; no val
# split, so val and test are the test sequences. Under data_root:
#   UAV-benchmark-M/M0101/img000001.jpg ...  (released)
#   annotations/train.json  annotations/test.json  (uavdt2coco.py --src
#       <data_root> --split <split> --out <data_root>/annotations/<split>.json)
# Move it with UAVDT_ROOT=/path/ (ending in '/') or the --cfg-options keys
# of ../README.md.
_base_ = './uav_data.py'
data_root = '{{$UAVDT_ROOT:data/UAVDT/}}'
# FOVEA's dataset-wide saliency (KDE-SD) of the training boxes, in the
# pixels of the 800 x 1333 resize, with _base_/fovea.py's KDE settings:
#   python tools/analysis/kde_prior.py <data_root>annotations/train.json \
#       <data_root>annotations/kde_prior_train.json --bandwidth 64 \
#       --amplitude 1 --lattice 31 51 --resize 1333 800
kde_prior = data_root + 'annotations/kde_prior_train.json'
train_dataloader = dict(dataset=dict(
    type='UAVDTDataset', data_root=data_root,
    ann_file='annotations/train.json',
    data_prefix=dict(img='UAV-benchmark-M/')))
val_dataloader = dict(dataset=dict(
    type='UAVDTDataset', data_root=data_root,
    ann_file='annotations/test.json',
    data_prefix=dict(img='UAV-benchmark-M/')))
test_dataloader = val_dataloader
# COCO's AP, then the dense-scene AP of drone papers (500 detections,
# AR@1/10/100/500, AI-TOD's very tiny / tiny / small / medium ranges)
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'annotations/test.json'),
                 dict(type='DenseCocoMetric',
                      ann_file=data_root + 'annotations/test.json')]
test_evaluator = val_evaluator
