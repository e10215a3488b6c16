# XFeat (Potje et al. 2024), the authors' checkpoint, sparse keypoints; mutual NN as the authors match them.
# Weights: `semloc weights get=xfeat` or features.xfeat.weights=PATH.
xfeat:
  name: xfeat
  weights: ${oc.env:SEMLOC_XFEAT_WEIGHTS,official:xfeat}
  max_keypoints: 4096
