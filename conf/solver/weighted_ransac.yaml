# Weighted RANSAC PnP: samples drawn with the matches' (semantic) weights; uniform when semantic=false.
name: weighted_ransac
max_reproj_error: 12.0
score: count              # count: inlier count (the paper) | weighted: summed sampling weight of the inliers
local_optimization: false # LO-RANSAC: refine each new best on its inliers (a semloc option; docs/paper.md measures it)
final_refinement: true    # robust non-linear refinement of the winner on its inliers
refinement_accept: support # the refined pose replaces the winner: support = if its inliers do not drop | msac = if its MSAC cost does not rise (PoseLib)
seed: ${seed}
