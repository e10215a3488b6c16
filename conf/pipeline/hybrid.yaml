# @package _global_
# The paper: NetVLAD top-k, SIFT + R2D2 (N8_big, multi-scale, top 20000) matched per kind, dense
# semantic map, semantic-score-weighted RANSAC.
defaults:
  - override /features: [rootsift, r2d2_paper]
  - override /retrieval: netvlad
method:
  name: hybrid
  description: "NetVLAD + RootSIFT + R2D2, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
