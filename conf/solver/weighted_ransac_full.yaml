# Weighted RANSAC PnP (the paper's weighted sampling) with every candidate pose scored on all matches
# (no preemptive subset) and PoseLib's rule for the final refinement (kept when its MSAC cost is not
# higher). Measured in docs/paper.md ("Why R2D2 and the hybrid lost to SIFT"): the same pipelines find
# the right pose more often when more than 90 % of the matches are wrong, at about 1.5x the solver time.
defaults:
  - weighted_ransac
  - _self_
preemptive: 0
refinement_accept: msac
