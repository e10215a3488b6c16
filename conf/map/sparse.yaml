# The sparse semantic map: labels on the SfM points of DATASET/sparse (needs points3D with tracks).
# every option and its default: plugins/mapping/sparse_map.py (SparseSemanticMap.Conf)
defaults:
  - /_defaults/map/sparse@_here_
  - _self_
name: sparse
