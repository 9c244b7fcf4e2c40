# The uniform baseline of the synthetic drone benchmark with Faster R-CNN
# (--detector faster-rcnn): mmdet's plain Resize of each 1536 x 1152 frame
# to the 512 x 384 canvas.
_base_ = ['./_base_/synthetic_drone.py', './_base_/faster-rcnn_r18-slim_p2.py',
          './_base_/schedule_cpu.py']
