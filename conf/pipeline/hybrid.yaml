# @package _global_
# The paper's hybrid features: SIFT + R2D2 (N8_big, multi-scale, top 20000), matched per kind, merged.
# Retrieval is DenseVLAD until NetVLAD's official weights can be configured (issue 6).
defaults:
  - override /features: [sift, r2d2_paper]
method:
  name: hybrid
  description: "SIFT + R2D2 hybrid features, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
