# Mutual nearest neighbours, no ratio test (the paper's setting for R2D2 and D2-Net).
# every option and its default: plugins/features/matchers.py (NearestNeighborMatcher.Conf)
defaults:
  - /_defaults/matcher/nearest_neighbor@_here_
  - _self_
name: nearest_neighbor
