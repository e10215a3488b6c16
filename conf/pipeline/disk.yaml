# @package _global_
# Table 1: one feature (disk) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - base/paper
  - override /features: [disk]
method:
  name: disk
  description: "NetVLAD + disk only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
