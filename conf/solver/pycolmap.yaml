# COLMAP's LO-RANSAC P3P + refinement through pycolmap, uniform sampling.
name: pycolmap
max_reproj_error: 12.0
seed: ${seed}
