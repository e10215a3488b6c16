# D2-Net with the official multiscale pyramid (0.5, 1, 2), as in NetVLAD/DenseVLAD + D2-Net baselines.
d2net_multiscale:
  name: d2net
  weights: ${oc.env:SEMLOC_D2NET_WEIGHTS,null}
  multiscale: true
  matcher: {ratio_test: null}
