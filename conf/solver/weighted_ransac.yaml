# Weighted RANSAC PnP: samples drawn with the matches' (semantic) weights; uniform when semantic=false.
name: weighted_ransac
max_reproj_error: 12.0
score: count              # count: inlier count (the paper) | weighted: summed sampling weight of the inliers
kind_score: sum           # several feature kinds: sum = one score over all matches (the paper) | log = sum over kinds of log(1 + the kind's score)
kind_sampling: pooled     # several feature kinds: pooled = samples from all matches (the paper) | stratified = batches take turns over the kinds
preemptive: 0             # every candidate scored on every match (the paper) | N: first on N random matches, the best few in full
local_optimization: false # LO-RANSAC: refine each new best on its inliers (a semloc option; docs/paper.md measures it)
final_refinement: true    # robust non-linear refinement of the winner on its inliers
refinement_accept: msac   # the refined pose replaces the winner: msac = if its MSAC cost does not rise (PoseLib) | support = if its inliers do not drop
seed: ${seed}
