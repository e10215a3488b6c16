# @package _global_
# Table 1: one feature (superpoint) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - base/paper
  - override /features: [superpoint]
method:
  name: superpoint
  description: "NetVLAD + superpoint only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
