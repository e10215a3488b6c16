# @package _global_
# Table 1: one feature (disk) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
defaults:
  - override /features: [disk]
  - override /retrieval: netvlad
method:
  name: disk
  description: "NetVLAD + disk only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
