# SuperPoint (DeTone et al. 2018), official demo frontend. features.superpoint.weights=/path/to/superpoint_v1.pth
# every option and its default: plugins/features/superpoint.py (SuperPoint.Conf)
defaults:
  - /_defaults/features/superpoint@superpoint
  - _self_
superpoint:
  name: superpoint
  weights: ${oc.env:SEMLOC_SUPERPOINT_WEIGHTS,null}
  matcher: {ratio_test: 0.9}      # the paper's setting for SuperPoint
