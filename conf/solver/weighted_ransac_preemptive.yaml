# semloc's earlier final solver (not the paper's): each batch's candidates ranked on 100 random matches and
# only the best few scored in full, and the refined pose kept only when its inlier support does not drop.
# Faster; finds fewer poses when more than 90 % of the matches are wrong (docs/paper.md measures it).
defaults:
  - weighted_ransac
  - _self_
preemptive: 100
refinement_accept: support
