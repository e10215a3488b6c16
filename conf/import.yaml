# semloc import kapture mapping=DIR [query=DIR] out=DATASET
# semloc import colmap model=SPARSE images=DIR [query=DIR [queries=FILE] [query_camera=...] [query_gt=FILE]] [holdout=[NAME,...]] out=DATASET
# semloc import imc calibration=DIR images=DIR [holdout=[NAME,...]] out=DATASET   (Image Matching Challenge ground truth)
# semloc import images images=DIR [query=DIR [queries=FILE] [query_camera=...]] [camera="PINHOLE W H fx fy cx cy"] out=DATASET   (SfM finds the poses)
# semloc import aachen root=DIR [version=1.0|1.1] out=DATASET
# semloc import robotcar root=DIR out=DATASET
# semloc import cmu root=DIR slice=N out=DATASET
format: ???               # kapture | colmap | imc | images | aachen | robotcar | cmu
mapping: null             # kapture: the folder holding sensors/ of the mapping (database) images
query: null               # kapture: the folder holding sensors/ of the queries (their poses become ground truth); colmap, images: a query image folder
# colmap, images: each query's intrinsics from queries (its line), else query_camera, else the photo's EXIF focal length
# (35 mm equivalent), else the database's one camera of its size; none of them: an error naming these options
queries: null             # colmap, images: FILE of `name MODEL W H params...` lines (hloc's / Aachen's queries_with_intrinsics.txt; names as paths in query=)
query_camera: null        # colmap, images: intrinsics shared by every query ("MODEL W H PARAMS...", COLMAP's order)
query_gt: null            # colmap: FILE of `name qw qx qy qz tx ty tz` (cam_from_world, the model's frame): the queries' ground truth
model: null               # colmap: sparse model folder (cameras/images/points3D .txt or .bin)
images: null              # colmap, imc: image folder; images: the database images, poses unknown
calibration: null         # imc: folder of calibration_<image>.h5 (K, R, T: x_cam = R X + T)
holdout: []               # colmap, imc: image names that become queries, their poses the ground truth (the points are dropped)
camera: null              # images: intrinsics shared by all database images ("MODEL W H PARAMS...", COLMAP's order); null = estimated
sfm:                      # images: COLMAP incremental SfM
  max_features: 4096
  max_image_size: 1600
  threads: 2
  mapper: {}              # COLMAP mapper options by name: +sfm.mapper.init_max_forward_motion=1.0 (a forward-moving capture)
prefix: ["", ""]          # kapture, images: prepended to database and query image names
root: null                # aachen | robotcar | cmu: the dataset as downloaded from visuallocalization.net
version: auto             # aachen: 1.0 (NVM model) | 1.1 (COLMAP model) | auto (1.1 when 3D-models/aachen_v_1_1 exists)
nvm_model: 0              # aachen 1.0: which model of a multi-model NVM file
slice: null               # cmu: the slice number (2-25)
out: ???
