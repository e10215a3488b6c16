# @package _global_
# The paper's method with disk matched by LightGlue (its released disk weights) instead of mutual NN.
defaults:
  - disk
  - _self_
features:
  disk:
    matcher:
      name: lightglue
      features: disk
      weights: ${oc.env:SEMLOC_DISK_LIGHTGLUE_WEIGHTS,official:disk_lightglue}
method:
  name: disk_lightglue
  description: "NetVLAD + disk matched by LightGlue, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
