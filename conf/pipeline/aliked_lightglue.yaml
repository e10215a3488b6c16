# @package _global_
# The paper's method with aliked matched by LightGlue (its released aliked weights) instead of mutual NN.
defaults:
  - aliked
  - _self_
features:
  aliked:
    matcher:
      name: lightglue
      features: aliked
      weights: ${oc.env:SEMLOC_ALIKED_LIGHTGLUE_WEIGHTS,official:aliked_lightglue}
method:
  name: aliked_lightglue
  description: "NetVLAD + aliked matched by LightGlue, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map"
