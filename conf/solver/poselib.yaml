# PoseLib LO-RANSAC P3P + refinement, uniform sampling (the unweighted baseline).
name: poselib
max_reproj_error: 12.0
seed: ${seed}
