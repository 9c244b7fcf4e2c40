# RetinaNet R50-FPN with the paper's ZoomDet settings on VisDrone2019-DET
# (../_base_/zoomdet.py's zoomdet_paper_preprocessor: free offsets, the
# detection loss through the warp, the 'authors' zoom loss), one line from
# the _zoomdet_ config, whose settings won on the synthetic proxy where
# these collapsed (docs/detectors.md).
_base_ = ['./retinanet_r50_fpn_uniform_4xb2-24e_visdrone.py',
          '../_base_/zoomdet.py']
model = dict(data_preprocessor=_base_.zoomdet_paper_preprocessor)
val_evaluator = [*_base_.val_evaluator, dict(type='ZoomRatioMetric')]
test_evaluator = val_evaluator
