# @package _global_
# From scratch on day images (the synthetic database and day queries), with night-like augmentation.
# The default architecture is the small one shipped with semloc (MobileNetV2 x0.5, 64-channel ASPP).
init: null
select: {db: null, day: null}
val_fraction: 0.15
arch: {backbone: mobilenetv2, width_mult: 0.5, output_stride: 16, aspp_channels: 64, low_project: 32}
epochs: 120
batch_size: 8
crop: [192, 256]
scale_range: [0.6, 1.25]
lr: 0.004
weight_decay: 0.0001
class_balanced: true
class_weight_max: 3.0       # higher buys recall of signs and people with false positives (lower IoU)
night_aug: 0.3
color_aug: 0.8
rare_crop: 0.5
rare_crop_power: 2.0
eval_every: 5
