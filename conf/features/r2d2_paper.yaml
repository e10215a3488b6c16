# R2D2 as the paper runs it: the N8_big network, multi-scale, top 20000 keypoints.
# features.r2d2_paper.weights=/path/to/r2d2_WASF_N8_big.pt (or set SEMLOC_R2D2_N8_BIG_WEIGHTS).
r2d2_paper:
  name: r2d2
  weights: ${oc.env:SEMLOC_R2D2_N8_BIG_WEIGHTS,null}
  top_k: 20000
  matcher: {ratio_test: null}
