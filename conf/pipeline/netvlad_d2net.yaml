# @package _global_
# Baseline of the benchmark: NetVLAD top-20 + D2-Net multi-scale, plain RANSAC (Dusmanu et al. 2019).
defaults:
  - override /features: [d2net_multiscale]
  - override /retrieval: netvlad
semantic: false
localize: {top_k: 20, top_k_by_condition: {night: 20}}
method:
  name: netvlad_d2net
  description: "NetVLAD top-20 + D2-Net multi-scale, no semantics"
  reference: "Dusmanu et al., D2-Net: a trainable CNN for joint detection and description, CVPR 2019"
