# COLMAP's LO-RANSAC P3P + refinement through pycolmap, uniform sampling.
# every option and its default: plugins/solvers/baselines.py (PycolmapSolver.Conf)
defaults:
  - /_defaults/solver/pycolmap@_here_
  - _self_
name: pycolmap
seed: ${seed}
