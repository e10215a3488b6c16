# @package _global_
# Table 1: one feature (xfeat) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - base/paper
  - override /features: [xfeat]
method:
  name: xfeat
  description: "NetVLAD + xfeat only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
