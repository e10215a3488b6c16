# @package _global_
# Plain SIFT (OpenCV's descriptor, L2) on the same dense semantic map, NetVLAD retrieval, semantic weighting.
# Not the paper's SIFT row: section 4's baseline is RootSIFT (pipeline=rootsift; docs/paper.md measures both).
defaults:
  - base/paper
  - override /features: [sift]
method:
  name: sift
  description: "NetVLAD + plain SIFT only, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
