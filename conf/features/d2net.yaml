# D2-Net (Dusmanu et al. 2019), single scale. features.d2net.weights=/path/to/d2_tf.pth
# every option and its default: plugins/features/d2net.py (D2Net.Conf)
defaults:
  - /_defaults/features/d2net@d2net
  - _self_
d2net:
  name: d2net
  weights: ${oc.env:SEMLOC_D2NET_WEIGHTS,null}
  matcher: {ratio_test: null}     # the paper: mutual NN, no ratio test
