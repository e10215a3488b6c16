# ALIKED n16 (Zhao et al. 2023), the authors' checkpoint; mutual NN, or LightGlue: pipeline=aliked_lightglue.
# Weights: `semloc weights get=aliked_n16` or features.aliked.weights=PATH.
aliked:
  name: aliked
  model: aliked-n16
  weights: ${oc.env:SEMLOC_ALIKED_WEIGHTS,official:aliked_n16}
  max_keypoints: 4096
