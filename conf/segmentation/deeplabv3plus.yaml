# DeepLabv3+ MobileNetV2 with VainF's Cityscapes checkpoint
# (best_deeplabv3plus_mobilenet_cityscapes_os16.pth): segmentation.weights=PATH or $SEMLOC_DEEPLAB_WEIGHTS.
name: deeplabv3plus
weights: null
backbone: mobilenetv2
output_stride: 16
label_set: train_id
window: null              # e.g. 768 for sliding windows on large images
scale: 1.0
device: ${device}
