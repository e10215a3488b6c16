# @package _global_
# Table 2 ablation: the hybrid pipeline with plain (uniform) RANSAC instead of semantic weighting.
defaults:
  - hybrid
  - _self_
semantic: false
method:
  name: hybrid_no_semantic
  description: "NetVLAD + RootSIFT + R2D2, dense map, uniform RANSAC (no semantics)"
  weighting: null
  map: null
