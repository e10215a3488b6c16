# semloc demo [preset=tiny|default] [out=RESULTS] [pipeline=NAME]
defaults:
  - common
  - override segmentation: synth   # the shipped segmenter, not the ground-truth label files
  - override retrieval: netvlad_synth   # the paper's NetVLAD retrieval, semloc's model of synthetic worlds
  - override map: depth            # fast: the world's ground-truth depth (flagged "GT depth"); map=mvs: from the images
  - _self_
preset: default
weights: synth           # the world is synthetic: semloc's models for every component that has one
out: semloc_demo          # world, map and results go under this folder
report: true              # also write OUT/report/ (semloc report): pages and pictures of every query
