# @package _global_
# Table 1: one feature (aliked) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - override /features: [aliked]
  - override /retrieval: netvlad
method:
  name: aliked
  description: "NetVLAD + aliked only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
