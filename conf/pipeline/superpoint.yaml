# @package _global_
# Table 1: one feature (superpoint) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - override /features: [superpoint]
  - override /retrieval: netvlad
method:
  name: superpoint
  description: "NetVLAD + superpoint only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
