# PoseLib LO-RANSAC P3P + refinement, uniform sampling (the unweighted baseline).
# every option and its default: plugins/solvers/baselines.py (PoseLibSolver.Conf)
defaults:
  - /_defaults/solver/poselib@_here_
  - _self_
name: poselib
seed: ${seed}
