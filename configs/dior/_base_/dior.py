# DIOR (Li et al., ISPRS J. 2020), the paper's remote-sensing set (Table 5):
# 23,463 images of 800 x 800, 20 classes; trained on trainval (5,862 train +
# 5,863 val images), evaluated on test (11,738 images), as the paper does.
# The setting is the UAV one ("the training setting and hyperparameters
# are the same", sec. 4): the 800 x 1333 window of ../../uav/_base_/
# uav_data.py (an 800 x 800 image stays 800 x 800), its pipelines and
# dataloaders (2 images per GPU). The authors' released DIOR data config
# resizes to 640 x 640 instead; the paper's text is followed here. Under
# data_root:
#   JPEGImages-trainval/  JPEGImages-test/  Annotations/  ImageSets/Main/
#       (released; the converter also reads Annotations/Horizontal Bounding
#       Boxes/ and other variants, see its docstring)
#   annotations/trainval.json  annotations/test.json  (dior2coco.py --src
#       <data_root> --split <split> --out <data_root>annotations/<split>.json)
# file_name in the jsons is relative to data_root (JPEGImages-test/
# 11726.jpg), hence the empty image prefix. Move it with DIOR_ROOT=/path/
# (ending in '/') or the --cfg-options keys of ../README.md.
_base_ = '../../uav/_base_/uav_data.py'
data_root = '{{$DIOR_ROOT:data/DIOR/}}'
train_dataloader = dict(dataset=dict(
    type='DIORDataset', data_root=data_root,
    ann_file='annotations/trainval.json', data_prefix=dict(img='')))
val_dataloader = dict(dataset=dict(
    type='DIORDataset', data_root=data_root,
    ann_file='annotations/test.json', data_prefix=dict(img='')))
test_dataloader = val_dataloader
# COCO's AP (Table 5 reports AP, AP50, APs/m/l)
val_evaluator = [dict(type='CocoMetric', metric='bbox',
                      ann_file=data_root + 'annotations/test.json')]
test_evaluator = val_evaluator
