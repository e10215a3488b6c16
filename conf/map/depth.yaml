# The dense semantic map from per-image depth maps (DATASET/depth/, or a COLMAP dense workspace).
name: depth
depth_source: dataset             # or colmap (with colmap_workspace=PATH holding stereo/depth_maps/)
colmap_workspace: null
depth_dtype: float16
stride: 4
voxel_size: 0.25
depth_tolerance: 0.02
void_vote: majority       # a point voted mostly void is void, removed (the paper's vote) | ignore: the argmax of its class votes
min_cone_deg: 5.0                 # floor of the mean cone (localize.visibility=mean_cone); the paper's cone has none
