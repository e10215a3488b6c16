# The small DeepLabv3+ shipped with semloc, trained on a synthetic world (seed 1) with
# `semloc train-segmenter` (day, then fine-tuned on 30 night images; README, "Shipped segmenter").
# For synthetic worlds only: it has never seen a real photograph.
name: deeplabv3plus
weights: semloc:synth_night
output_stride: 16
device: ${device}
