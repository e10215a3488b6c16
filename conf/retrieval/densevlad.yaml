# DenseVLAD (Torii et al. 2015): dense RootSIFT, VLAD over a database codebook, PCA-whitening. No weights.
# every option and its default: plugins/retrieval/densevlad.py (DenseVLAD.Conf)
defaults:
  - /_defaults/retrieval/densevlad@_here_
  - _self_
name: densevlad
step: 5
seed: ${seed}
