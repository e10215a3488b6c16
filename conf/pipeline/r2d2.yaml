# @package _global_
# Table 1: one feature (r2d2) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - override /features: [r2d2_paper]
  - override /retrieval: netvlad
method:
  name: r2d2
  description: "NetVLAD + r2d2 only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
