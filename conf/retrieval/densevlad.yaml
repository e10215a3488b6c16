# DenseVLAD (Torii et al. 2015): dense RootSIFT, VLAD over a database codebook, PCA-whitening. No weights.
name: densevlad
clusters: 64
step: 5
seed: ${seed}
