# ALIKED n16 (Zhao et al. 2023), the authors' checkpoint; mutual NN, or LightGlue: pipeline=aliked_lightglue.
# Weights: `semloc weights get=aliked_n16` or features.aliked.weights=PATH.
# every option and its default: plugins/features/aliked.py (ALIKED.Conf)
defaults:
  - /_defaults/features/aliked@aliked
  - _self_
aliked:
  name: aliked
  weights: ${oc.env:SEMLOC_ALIKED_WEIGHTS,official:aliked_n16}
