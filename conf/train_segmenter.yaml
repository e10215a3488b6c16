# semloc train-segmenter data=[DATASET,...] out=DIR [recipe=day|night_finetune] [init=CKPT] [overrides]
# Trains DeepLabv3+ on DATASET/images + DATASET/semantics (uint8 train ids). Database images count as
# condition `db`; queries take theirs from conditions.txt. `select` caps the training images per
# condition; `val_fraction` of each condition is held out for the mIoU report.
defaults:
  - recipe: day
  - _self_

data: ???
out: ???
seed: 0
device: cpu
num_threads: null
resume: true              # continue from OUT/last.pt when it exists (same config)
