# semloc demo [preset=tiny|default] [out=RESULTS] [pipeline=NAME]
defaults:
  - common
  - override segmentation: synth   # the shipped segmenter, not the ground-truth label files
  - _self_
preset: default
out: semloc_demo          # world, map and results go under this folder
report: true              # also write OUT/report/ (semloc report): pages and pictures of every query
