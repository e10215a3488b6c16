# R2D2 as the paper runs it: the N8_big network, multi-scale, top 20000 keypoints.
# features.r2d2_paper.weights=/path/to/r2d2_WASF_N8_big.pt (or set SEMLOC_R2D2_N8_BIG_WEIGHTS).
# every option and its default: plugins/features/r2d2.py (R2D2.Conf)
defaults:
  - /_defaults/features/r2d2@r2d2_paper
  - _self_
r2d2_paper:
  name: r2d2
  weights: ${oc.env:SEMLOC_R2D2_N8_BIG_WEIGHTS,null}
  top_k: 20000
  matcher: {ratio_test: null}
