# @package _global_
# Baseline: DenseVLAD top-20 + D2-Net multi-scale, plain RANSAC.
defaults:
  - override /features: [d2net_multiscale]
  - override /retrieval: densevlad
semantic: false
localize: {top_k: 20, top_k_by_condition: {night: 20}}
method:
  name: densevlad_d2net
  description: "DenseVLAD top-20 + D2-Net multi-scale, no semantics"
  reference: "Dusmanu et al., D2-Net, CVPR 2019 (DenseVLAD: Torii et al., CVPR 2015)"
