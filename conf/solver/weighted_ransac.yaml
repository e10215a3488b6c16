# Weighted RANSAC PnP: samples drawn with the matches' (semantic) weights; uniform when semantic=false.
# every option and its default: plugins/solvers/weighted_ransac.py (WeightedRansac.Conf)
defaults:
  - /_defaults/solver/weighted_ransac@_here_
  - _self_
name: weighted_ransac
seed: ${seed}
