# ZoomDet-rb (paper sec. 4.3, Table 7: "the backbone is reused for OffsetNet
# backbone") for the UAV configs: no stand-alone OffsetNet; the image is
# resized uniformly (zoom_on='features') and the detector's own ResNet-50
# predicts the offsets from its C3 level (512 channels, stride 8: the depth
# of OffsetNet's ResNet-18 stem + 2 stages) through one zero-initialised
# 3 x 3 convolution (9,218 parameters), trained with the detector. The
# child wraps its backbone in FeatureZoomBackbone, which zooms every level
# it returns; the GT moves with the same grid, so the neck and the heads
# train and predict in zoomed space, and the BoxWarpHook maps the
# predictions back. The zoom loss is ZoomDet's ('authors' preset).
custom_hooks = [dict(type='BoxWarpHook')]
zoomdet_rb_preprocessor = dict(
    type='ZoomDetDataPreprocessor',
    zoom_on='features',
    zoom_loss=dict(type='ZoomLoss', preset='authors'))
