# Two retrievers, rankings fused (union interleave or reciprocal rank fusion).
# every option and its default: plugins/retrieval/hybrid.py (HybridRetrieval.Conf)
defaults:
  - /_defaults/retrieval/hybrid@_here_
  - _self_
name: hybrid
first: {name: densevlad, seed: "${seed}"}
second: {name: netvlad, weights: "${oc.env:SEMLOC_NETVLAD_WEIGHTS,null}"}
