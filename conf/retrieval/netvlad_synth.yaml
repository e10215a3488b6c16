# NetVLAD trained by semloc on synthetic worlds (`semloc train-retrieval`, README "Shipped models"):
# the shipped segmenter's MobileNetV2 x0.5 encoder, NetVLAD (64 clusters), PCA-whitening.
# For synthetic worlds only: it has never seen a real photograph.
# every option and its default: plugins/retrieval/netvlad.py (NetVLAD.Conf)
defaults:
  - /_defaults/retrieval/netvlad@_here_
  - _self_
name: netvlad
weights: semloc:netvlad_synth
resize_max: 320
