# D2-Net (Dusmanu et al. 2019), single scale. features.d2net.weights=/path/to/d2_tf.pth
d2net:
  name: d2net
  weights: ${oc.env:SEMLOC_D2NET_WEIGHTS,null}
  multiscale: false
  matcher: {ratio_test: null}     # the paper: mutual NN, no ratio test
