# Mutual nearest neighbours with Lowe's ratio test (SIFT; 0.9 for SuperPoint in the paper).
# every option and its default: plugins/features/matchers.py (NearestNeighborMatcher.Conf)
defaults:
  - /_defaults/matcher/nearest_neighbor@_here_
  - _self_
name: nearest_neighbor
ratio_test: 0.8
