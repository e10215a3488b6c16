# The dense semantic map from images: SfM points (the dataset's, or triangulated with its known poses),
# PatchMatch MVS per database image (torch; CPU or CUDA), the paper's filter (a depth is kept when at
# least min_views neighbour depth maps agree within tau), then the semantic fusion of map=depth.
name: mvs
sfm: auto                 # auto: the dataset's points, but triangulated when they are a synthetic world's (ground truth); triangulate; dataset
sfm_pairs: 20             # triangulation matches each image with its 20 nearest cameras facing its way (0 = all pairs)
sfm_threads: 1            # COLMAP threads for the triangulation: 1 = the same points on every run (2 varies them)
depth_dtype: float16
stride: 4
voxel_size: 0.25
depth_tolerance: 0.02
void_vote: majority       # a point voted mostly void is void, removed (the paper's vote) | ignore: the argmax of its class votes
lift_fill: none           # none: database keypoints lift by the filtered depth (the paper); neighbours: a lift-only
                          # fill of its holes from neighbour views (raw depth they agree with, else their depth)
lift_fill_views: 16       # lift_fill=neighbours: the nearest database cameras facing within 60 degrees
patchmatch:
  num_sources: 5
  levels: 3
  iterations: 3
  fine_iterations: 1
  fine_candidates: all    # full-resolution and geometric rounds: propagation at 1 and 5 px, refinement, random depth/normal (local: 1 px + refinement)
  warp: exact             # the patch's homography divided per sample, as COLMAP's; first_order: linearized about each pixel (docs/mvs.md)
  geom_iterations: 2      # > 0: rounds with the forward-backward reprojection error through neighbour depths (COLMAP's geom_consistency)
  scale: 1.0
  depth_near: 0.5         # hypotheses reach down to half the nearest sparse point (0: COLMAP's 1st-percentile rule alone)
  max_cost: null          # no photometric cost cut before the filter (the paper) | 0.7: semloc's earlier cut (docs/mvs.md)
  min_views: 1            # N: the paper's permissive choice
  tau: 0.01
  device: ${device}
  kernel: auto            # the matching cost: numba (compiled per pixel) on a CPU, torch on CUDA; torch = the tensor code everywhere
