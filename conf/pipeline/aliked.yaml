# @package _global_
# Table 1: one feature (aliked) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - base/paper
  - override /features: [aliked]
method:
  name: aliked
  description: "NetVLAD + aliked only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
