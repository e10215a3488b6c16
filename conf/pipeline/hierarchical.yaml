# @package _global_
# hloc-style hierarchical localization: NetVLAD + SuperPoint, retrieved images clustered by
# covisibility, one PnP per cluster, the pose with most inliers wins; no semantics.
defaults:
  - override /features: [superpoint]
  - override /retrieval: netvlad
semantic: false
localize: {clustering: covisibility, drop_dynamic_matches: false}   # hloc uses no segmentation
method:
  name: hierarchical
  description: "NetVLAD + SuperPoint, covisibility clusters, PnP per cluster (hloc)"
  reference: "Sarlin et al., From coarse to fine: robust hierarchical localization at large scale, CVPR 2019"
