# @package _global_
# Table 1: one feature (r2d2) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - base/paper
  - override /features: [r2d2_paper]
method:
  name: r2d2
  description: "NetVLAD + r2d2 only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
