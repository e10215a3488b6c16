# XFeat (Potje et al. 2024), the authors' checkpoint, sparse keypoints; mutual NN as the authors match them.
# Weights: `semloc weights get=xfeat` or features.xfeat.weights=PATH.
# every option and its default: plugins/features/xfeat.py (XFeat.Conf)
defaults:
  - /_defaults/features/xfeat@xfeat
  - _self_
xfeat:
  name: xfeat
  weights: ${oc.env:SEMLOC_XFEAT_WEIGHTS,official:xfeat}
