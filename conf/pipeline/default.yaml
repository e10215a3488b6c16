# @package _global_
# The paper's method with the parts that need nothing from outside.
method:
  name: default
  description: "RootSIFT + DenseVLAD top-k, ${.map}, ${.weighting}"
  weighting: "semantic-score-weighted RANSAC"
  map: "dense semantic map from depth"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
