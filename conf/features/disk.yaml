# DISK (Tyszkiewicz et al. 2020), the authors' depth checkpoint; matched by mutual NN (the `matcher` group),
# or by LightGlue: pipeline=disk_lightglue. Weights: `semloc weights get=disk` or features.disk.weights=PATH.
# every option and its default: plugins/features/disk.py (DISK.Conf)
defaults:
  - /_defaults/features/disk@disk
  - _self_
disk:
  name: disk
  weights: ${oc.env:SEMLOC_DISK_WEIGHTS,official:disk}
