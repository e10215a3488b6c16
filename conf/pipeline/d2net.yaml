# @package _global_
# Table 1: one feature (D2-Net, multi-scale) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - base/paper
  - override /features: [d2net_multiscale]   # the paper's multi-scale detection (features=[d2net]: single scale)
method:
  name: d2net
  description: "NetVLAD + d2net only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
