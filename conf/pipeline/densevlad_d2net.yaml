# @package _global_
# Baseline: DenseVLAD top-20 + D2-Net multi-scale, plain RANSAC.
defaults:
  - netvlad_d2net
  - override /retrieval: densevlad
  - _self_
method:
  name: densevlad_d2net
  description: "DenseVLAD top-20 + D2-Net multi-scale, no semantics"
  reference: "Dusmanu et al., D2-Net, CVPR 2019 (DenseVLAD: Torii et al., CVPR 2015)"
