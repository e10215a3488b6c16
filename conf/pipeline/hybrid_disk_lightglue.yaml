# @package _global_
# A hybrid of SIFT (mutual NN + ratio 0.8) and DISK matched by LightGlue: a matcher per feature kind.
defaults:
  - base/paper
  - override /features: [sift, disk]
features:
  disk:
    matcher:
      name: lightglue
      features: disk
      weights: ${oc.env:SEMLOC_DISK_LIGHTGLUE_WEIGHTS,official:disk_lightglue}
method:
  name: hybrid_disk_lightglue
  description: "NetVLAD + SIFT + DISK (LightGlue), ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
