# The small DeepLabv3+ shipped with semloc, trained on a synthetic world (seed 1) with
# `semloc train-segmenter` (day, then fine-tuned on 30 night images; README, "Shipped models").
# For synthetic worlds only: it has never seen a real photograph.
# every option and its default: plugins/segmentation/deeplab.py (DeepLab.Conf)
defaults:
  - /_defaults/segmentation/deeplabv3plus@_here_
  - _self_
name: deeplabv3plus
weights: semloc:synth_night
device: ${device}
