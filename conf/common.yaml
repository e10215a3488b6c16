# What every command that localizes shares. The defaults list reads as the method's table of contents.
defaults:
  - dataset: benchmark
  - features: [rootsift]          # a list: RootSIFT is the paper's SIFT (section 4); features=[rootsift,r2d2_paper] its hybrid
  - matcher: mutual_nn            # default matcher; each feature may override options under `matcher:`
  - retrieval: auto              # synthetic world: NetVLAD (semloc's model); real photos: DenseVLAD (no weights)
  - segmentation: auto           # synthetic world: semloc's segmenter; real photos: Cityscapes ESPNetv2
  - map: mvs                     # the map from the images (map=depth reads DATASET/depth/: on a synthetic world, ground truth)
  - solver: weighted_ransac       # the final pose
  - solver@temp_solver: poselib   # the temporary pose per retrieved image (for its semantic score)
  - scorer: image_consistency     # semantic weights of the matches: per retrieved image (the paper) or per match
  - executor: local               # where per-query work runs: worker processes on this machine (workers=auto: every core)
  - _self_
  - pipeline: default             # last: a pipeline file overrides any key above (semantic, localize, ...)

seed: 0                   # every random choice (RANSAC, codebooks) derives from it
semantic: true            # false = the paper's "without semantic" ablation (uniform RANSAC sampling)
device: cpu               # cpu | cuda | auto, for the learned components
num_threads: null         # torch threads; null = torch's default
weights: auto             # auto: synth on a synthetic world, else default | default: each component's weights
                          # option | synth: semloc's models trained on synthetic worlds for every learned component
                          # that has one (NetVLAD; README "Shipped models")

localize:
  top_k: 20                       # retrieved database images per query (paper: 20 day)
  top_k_by_condition: {night: 30} # per-condition k (conditions.txt): exact name, else the longest key that is a
                                  # prefix up to - or _ (night-rain takes night's k), else top_k
  min_matches: 12                 # 2D-3D matches a retrieved image needs for its temporary pose
  min_temp_inliers: 10            # a temporary pose with fewer inliers is not scored (score 0)
  depth_tolerance: 0.1            # neighbours within this relative inverse depth are interpolated (else left out)
  lift: depth                     # 2D-3D of a database keypoint: depth (the paper: its image's depth map) | sfm_then_depth
                                  # (the map's triangulated SfM point of an observation within lift_radius px, else the
                                  # depth map; map=mvs maps; measured in docs/mvs.md) | sfm (the triangulated point only:
                                  # hloc's triangulated map, as a reference; docs/real.md)
  lift_radius: 1.0                # pixels (sfm_then_depth)
  distance_margin: 0.0            # widen eq. (1): d_min (1 - m) < |C_Q - X| < d_max (1 + m)
  cone_margin_deg: 0.0            # widen eq. (2) by this many degrees
  visibility: paper               # eq. (2)'s cone: paper (bisector of the extreme lines of sight, half-angle = their
                                  # angle) | mean_cone (mean direction, largest deviation, map.min_cone_deg floor)
  projected_points: all           # semantic score projects: all visible map points (paper) | retrieved_image (its points)
  max_scale_change: null          # s: the final RANSAC counts a match only where the pose puts its point within s times
                                  # (1/s) the depth its database image saw it at (null: the paper, any depth in front;
                                  # pipeline hybrid_superpoint_robust; measured in docs/features.md)
  drop_dynamic_matches: true      # no 2D-3D match on a dynamic class of the database segmentation (paper: none in the map)
  max_queries: null               # localize only the first N queries (quick looks)
  conditions: null                # localize only the queries of these conditions (conditions.txt; night also takes night-rain), e.g. [night]
  cache_images: 64                # database images (features, depth, visibility) kept in memory
  query_cache: null               # DIR: keep query features there, by feature config (`compare` sets it)
  clustering: none                # covisibility: one pose per covisibility cluster of the retrieved images, most inliers wins (hloc)
  accept:                         # a pose is `accepted` (results.json; evaluate reports how often that is right) when
    min_inliers: 12               #   it has at least this many final inliers,  (calibrated on the default world,
    min_hull_fraction: 0.08       #   their convex hull covers at least this share of the image,   seed 1: docs/paper.md)
    min_image_score: 1            #   and (semantic runs) the image giving most of them has this semantic score

evaluate:                 # the evaluation's thresholds; null/{} = the benchmark's (and DATASET/thresholds.txt's, if any)
  thresholds: null        # for every condition, e.g. [[0.01,1],[0.02,2],[0.05,5]] ([position in scene units, degrees] x3)
  thresholds_by_condition: {}   # per condition (exact or prefix), e.g. +evaluate.thresholds_by_condition.night=[[0.5,2],[1,5],[5,10]]
