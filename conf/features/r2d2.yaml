# R2D2 (Revaud et al. 2019), official multi-scale extraction and defaults. Needs the official weights:
# features.r2d2.weights=/path/to/r2d2_WASF_N16.pt (or set SEMLOC_R2D2_WEIGHTS).
r2d2:
  name: r2d2
  weights: ${oc.env:SEMLOC_R2D2_WEIGHTS,null}
  top_k: 5000
  matcher: {ratio_test: null}     # the paper: mutual nearest neighbours, no ratio test
