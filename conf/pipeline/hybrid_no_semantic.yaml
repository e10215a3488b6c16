# @package _global_
# Table 2 ablation: the hybrid pipeline with plain (uniform) RANSAC instead of semantic weighting.
defaults:
  - override /features: [rootsift, r2d2_paper]
  - override /retrieval: netvlad
semantic: false
method:
  name: hybrid_no_semantic
  description: "NetVLAD + RootSIFT + R2D2, dense map, uniform RANSAC (no semantics)"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
