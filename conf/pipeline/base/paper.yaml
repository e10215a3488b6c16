# @package _global_
# What the paper's pipelines share (each pipeline file starts from it): NetVLAD retrieval, the paper as reference.
defaults:
  - override /retrieval: netvlad
method:
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
