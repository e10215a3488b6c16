# Weighted RANSAC PnP: samples drawn with the matches' (semantic) weights; uniform when semantic=false.
name: weighted_ransac
max_reproj_error: 12.0
seed: ${seed}
