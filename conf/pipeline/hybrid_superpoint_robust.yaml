# @package _global_
# hybrid_superpoint (SIFT + SuperPoint pooled) with semloc's options, none of them the paper's: the final
# RANSAC counts a match only at a plausible depth (localize.max_scale_change: 2), scores every candidate
# on every match and keeps the refined pose by PoseLib's rule (solver=weighted_ransac_full), and refines
# each new best on its inliers (LO-RANSAC). docs/features.md ("A hybrid against its best member, over
# four RANSAC seeds") measures them against the plain pooling. SuperPoint's weights (non-commercial):
# features.superpoint.weights=official:superpoint.
defaults:
  - hybrid_superpoint
  - override /solver: weighted_ransac_full
  - _self_
localize:
  max_scale_change: 2
solver:
  local_optimization: true
method:
  name: hybrid_superpoint_robust
  description: "NetVLAD + SIFT + SuperPoint, ${.map}, ${.weighting} with depth-plausible inliers, full scoring and LO"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features; semloc's options"
