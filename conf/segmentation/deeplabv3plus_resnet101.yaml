# DeepLabv3+ ResNet-101 with VainF's Cityscapes checkpoint
# (best_deeplabv3plus_resnet101_cityscapes_os16.pth.tar): segmentation.weights=PATH or $SEMLOC_DEEPLAB_WEIGHTS.
name: deeplabv3plus
weights: null
backbone: resnet101
output_stride: 16
label_set: train_id
window: null
scale: 1.0
device: ${device}
