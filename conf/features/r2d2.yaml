# R2D2 (Revaud et al. 2019), official multi-scale extraction and defaults. Needs the official weights:
# features.r2d2.weights=/path/to/r2d2_WASF_N16.pt (or set SEMLOC_R2D2_WEIGHTS).
# every option and its default: plugins/features/r2d2.py (R2D2.Conf)
defaults:
  - /_defaults/features/r2d2@r2d2
  - _self_
r2d2:
  name: r2d2
  weights: ${oc.env:SEMLOC_R2D2_WEIGHTS,null}
  matcher: {ratio_test: null}     # the paper: mutual nearest neighbours, no ratio test
