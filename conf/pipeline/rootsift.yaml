# @package _global_
# Table 1: RootSIFT, the paper's SIFT baseline (section 4), on the same dense semantic map, NetVLAD, semantic weighting.
defaults:
  - base/paper
  - override /features: [rootsift]
method:
  name: rootsift
  description: "NetVLAD + rootsift only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
