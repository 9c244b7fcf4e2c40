# Faster R-CNN R50-FPN with the paper's ZoomDet settings on UAVDT
# (../_base_/zoomdet.py's zoomdet_paper_preprocessor: free offsets, the
# detection loss through the warp, the 'authors' zoom loss), one line from
# the _zoomdet_ config, whose settings won on the synthetic proxy where
# these collapsed (docs/detectors.md).
_base_ = ['./faster-rcnn_r50_fpn_uniform_4xb2-24e_uavdt.py',
          '../_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_paper_preprocessor)
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
