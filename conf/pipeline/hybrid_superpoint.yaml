# @package _global_
# A hybrid of SIFT and SuperPoint, SIFT by mutual NN + ratio 0.8, SuperPoint by mutual NN + ratio 0.9
# (the paper's settings), pooled. SuperPoint's weights are never a default (non-commercial licence):
# features.superpoint.weights=official:superpoint (semloc weights get=superpoint).
defaults:
  - base/paper
  - override /features: [sift, superpoint]
method:
  name: hybrid_superpoint
  description: "NetVLAD + SIFT + SuperPoint, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
