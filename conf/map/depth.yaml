# The dense semantic map from per-image depth maps (DATASET/depth/, or a COLMAP dense workspace).
# every option and its default: plugins/mapping/depth_map.py (DepthSemanticMap.Conf)
defaults:
  - /_defaults/map/depth@_here_
  - _self_
name: depth
