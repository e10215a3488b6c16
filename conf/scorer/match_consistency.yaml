# Toft et al. ECCV 2018: a semantic consistency score per match, over the poses it allows given gravity
# and camera height (taken from the query's strongest temporary pose).
name: match_consistency
yaw_range_deg: 20.0
yaw_steps: 9
height_range: 0.5
height_steps: 3
max_points: 500
max_matches_per_image: 150
seed: ${seed}
