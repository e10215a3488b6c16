# @package _global_
# The paper: NetVLAD top-k, SIFT + R2D2 (N8_big, multi-scale, top 20000) matched per kind, dense
# semantic map, semantic-score-weighted RANSAC.
defaults:
  - base/paper
  - override /features: [rootsift, r2d2_paper]
method:
  name: hybrid
  description: "NetVLAD + RootSIFT + R2D2, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
