# @package _global_
# A hybrid of SIFT and ALIKED (n16), SIFT by mutual NN + ratio 0.8, ALIKED by mutual NN, pooled.
defaults:
  - base/paper
  - override /features: [sift, aliked]
method:
  name: hybrid_aliked
  description: "NetVLAD + SIFT + ALIKED, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
