# @package _global_
# Table 1: one feature (sift) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - override /features: [sift]
  - override /retrieval: netvlad
method:
  name: sift
  description: "NetVLAD + sift only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
