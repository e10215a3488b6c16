# @package _global_
# Semantic scores from the sparse SfM points instead of the dense map (the paper's sparse-vs-dense test).
defaults:
  - base/paper
  - override /features: [rootsift, r2d2_paper]
  - override /map: sparse
method:
  name: sparse_semantic
  description: "NetVLAD + RootSIFT + R2D2, sparse semantic map, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
