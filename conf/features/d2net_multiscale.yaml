# D2-Net with the official multiscale pyramid (0.5, 1, 2), as in NetVLAD/DenseVLAD + D2-Net baselines.
# every option and its default: plugins/features/d2net.py (D2Net.Conf)
defaults:
  - /_defaults/features/d2net@d2net_multiscale
  - _self_
d2net_multiscale:
  name: d2net
  weights: ${oc.env:SEMLOC_D2NET_WEIGHTS,null}
  multiscale: true
  matcher: {ratio_test: null}
