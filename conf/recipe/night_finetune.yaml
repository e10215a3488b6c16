# @package _global_
# The paper's recipe: start from a day-trained model (init=CKPT) and fine-tune with 30 labelled night
# images. 120 day images (90 database, 30 day queries) are replayed beside them at a low learning rate
# so that day segmentation is not forgotten (30 replayed at lr 0.001 lost 0.08 day mIoU; these 0.016).
init: ???
select: {night: 30, db: 90, day: 30}
val_fraction: 0.15
arch: {}
epochs: 15
batch_size: 8
crop: [192, 256]
scale_range: [0.6, 1.25]
lr: 0.0005
weight_decay: 0.0001
class_balanced: true
class_weight_max: 3.0       # higher buys recall of signs and people with false positives (lower IoU)
night_aug: 0.3
color_aug: 0.8
rare_crop: 0.5
rare_crop_power: 2.0
eval_every: 5
