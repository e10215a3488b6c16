# What every command that localizes shares. The defaults list reads as the method's table of contents.
defaults:
  - dataset: benchmark
  - features: [sift]
  - matcher: mutual_nn_ratio
  - segmentation: label_files
  - solver: poselib
  - pipeline: default
  - _self_

seed: 0                   # every random choice (RANSAC, codebooks) derives from it
device: cpu               # cpu | cuda | auto, for the learned components
num_threads: null         # torch threads; null = torch's default
