# @package _global_
# Section 3.4: NetVLAD and the vocabulary tree together (rankings fused).
defaults:
  - override /features: [rootsift, r2d2_paper]
  - override /retrieval: hybrid
retrieval:
  first: {name: vocab_tree, seed: "${seed}"}
  second: {name: netvlad, weights: "${oc.env:SEMLOC_NETVLAD_WEIGHTS,null}"}
method:
  name: hybrid_retrieval
  description: "NetVLAD + vocabulary tree (fused) + RootSIFT + R2D2, ${.map}, ${.weighting}"
  weighting: "weighted RANSAC"
  map: "dense semantic map"
  reference: "Shi et al., dense semantic 3D map based long-term visual localization with hybrid features"
