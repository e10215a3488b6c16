# ALIKED n32 (the larger model). Weights: `semloc weights get=aliked_n32` or features.aliked_n32.weights=PATH.
# every option and its default: plugins/features/aliked.py (ALIKED.Conf)
defaults:
  - /_defaults/features/aliked@aliked_n32
  - _self_
aliked_n32:
  name: aliked
  model: aliked-n32
  weights: ${oc.env:SEMLOC_ALIKED_N32_WEIGHTS,official:aliked_n32}
