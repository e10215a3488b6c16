# @package _global_
# The paper's recipe: start from a day-trained model (init=CKPT) and fine-tune with 30 labelled night
# images. 30 database (day) images are replayed beside them so that day segmentation is not forgotten.
init: ???
select: {night: 30, db: 30}
val_fraction: 0.33
arch: {}
epochs: 15
batch_size: 8
crop: [192, 256]
scale_range: [0.6, 1.25]
lr: 0.001
weight_decay: 0.0001
class_balanced: true
night_aug: 0.3
color_aug: 0.8
rare_crop: 0.5
eval_every: 1
