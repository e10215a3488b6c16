# @package _global_
# Section 3.4: a vocabulary tree (RootSIFT, TF-IDF, spatial re-ranking) instead of NetVLAD.
defaults:
  - override /features: [rootsift, r2d2_paper]
  - override /retrieval: vocab_tree
method:
  name: vocab_tree
  description: "vocabulary tree + RootSIFT + R2D2, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
