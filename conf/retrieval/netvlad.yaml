# NetVLAD (Arandjelovic et al. 2016), VGG16 + NetVLAD + whitening to 4096-D, Relja's Pitts30K model.
# retrieval.weights=/path/to/Pitts30K_struct.mat (or SEMLOC_NETVLAD_WEIGHTS); null = RANDOM weights (tests only).
# every option and its default: plugins/retrieval/netvlad.py (NetVLAD.Conf)
defaults:
  - /_defaults/retrieval/netvlad@_here_
  - _self_
name: netvlad
weights: ${oc.env:SEMLOC_NETVLAD_WEIGHTS,null}
