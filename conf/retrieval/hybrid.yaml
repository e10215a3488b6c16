# Two retrievers, rankings fused (union interleave or reciprocal rank fusion).
name: hybrid
first: {name: densevlad, seed: "${seed}"}
second: {name: netvlad, weights: "${oc.env:SEMLOC_NETVLAD_WEIGHTS,null}"}
fusion: union
