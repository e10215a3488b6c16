# @package _global_
# Table 1: RootSIFT, the paper's SIFT baseline (section 4), on the same dense semantic map, NetVLAD, semantic weighting.
defaults:
  - override /features: [rootsift]
  - override /retrieval: netvlad
method:
  name: rootsift
  description: "NetVLAD + rootsift only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
