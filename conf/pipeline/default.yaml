# @package _global_
# The paper's method with the parts that need nothing from outside.
method:
  name: default
  description: "SIFT, dense semantic map, semantic-score-weighted RANSAC (parts that need no weights)"
  reference: "Shi et al., Visual localization using sparse semantic 3D map (and its dense hybrid extension)"
