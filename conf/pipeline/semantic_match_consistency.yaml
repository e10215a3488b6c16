# @package _global_
# Toft et al.: a semantic consistency score per 2D-3D match (not per retrieved image) over the poses the
# match allows given gravity and camera height, used as RANSAC sampling weight; sparse semantic map.
defaults:
  - override /features: [sift]
  - override /retrieval: netvlad
  - override /map: sparse
  - override /scorer: match_consistency
method:
  name: semantic_match_consistency
  description: "NetVLAD + SIFT, sparse semantic map, ${.weighting}"
  weighting: "per-match semantic consistency weights"
  reference: "Toft et al., Semantic match consistency for long-term visual localization, ECCV 2018"
