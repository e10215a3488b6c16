# @package _global_
# Plain SIFT (OpenCV's descriptor, L2) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
# Not the paper's SIFT row: section 4's baseline is RootSIFT (pipeline=rootsift; docs/paper.md measures both).
defaults:
  - override /features: [sift]
  - override /retrieval: netvlad
method:
  name: sift
  description: "NetVLAD + plain SIFT only, dense semantic map, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
