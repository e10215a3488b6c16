# @package _global_
# A hybrid of SIFT and ALIKED (n16), SIFT by mutual NN + ratio 0.8, ALIKED by mutual NN, pooled.
defaults:
  - override /features: [sift, aliked]
  - override /retrieval: netvlad
method:
  name: hybrid_aliked
  description: "NetVLAD + SIFT + ALIKED, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
