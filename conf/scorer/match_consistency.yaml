# Toft et al. ECCV 2018: a semantic consistency score per match, over the poses it allows given gravity
# and camera height (taken from the query's strongest temporary pose).
# every option and its default: plugins/scoring/consistency.py (MatchConsistency.Conf)
defaults:
  - /_defaults/scorer/match_consistency@_here_
  - _self_
name: match_consistency
seed: ${seed}
