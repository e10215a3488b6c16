# DISK (Tyszkiewicz et al. 2020), the authors' depth checkpoint; matched by mutual NN (the `matcher` group),
# or by LightGlue: pipeline=disk_lightglue. Weights: `semloc weights get=disk` or features.disk.weights=PATH.
disk:
  name: disk
  weights: ${oc.env:SEMLOC_DISK_WEIGHTS,official:disk}
  max_keypoints: 4096
