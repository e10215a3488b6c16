# DeepLabv3+ MobileNetV2 with VainF's Cityscapes checkpoint
# (best_deeplabv3plus_mobilenet_cityscapes_os16.pth): segmentation.weights=PATH or $SEMLOC_DEEPLAB_WEIGHTS.
# every option and its default: plugins/segmentation/deeplab.py (DeepLab.Conf)
defaults:
  - /_defaults/segmentation/deeplabv3plus@_here_
  - _self_
name: deeplabv3plus
device: ${device}
