# @package _global_
# The paper's method with the parts that need nothing from outside.
method:
  name: default
  description: "RootSIFT + DenseVLAD top-k, dense semantic map from depth, semantic-score-weighted RANSAC"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
