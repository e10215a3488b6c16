# semloc import kapture mapping=DIR [query=DIR] out=DATASET
# semloc import colmap model=SPARSE images=DIR out=DATASET
# semloc import aachen root=DIR [version=1.0|1.1] out=DATASET
# semloc import robotcar root=DIR out=DATASET
# semloc import cmu root=DIR slice=N out=DATASET
format: ???               # kapture | colmap | aachen | robotcar | cmu
mapping: null             # kapture: the folder holding sensors/ of the mapping (database) images
query: null               # kapture: the folder holding sensors/ of the queries (their poses become ground truth)
model: null               # colmap: sparse model folder (cameras/images/points3D .txt or .bin)
images: null              # colmap: image folder
prefix: ["", ""]          # kapture: prepended to database and query image names
root: null                # aachen | robotcar | cmu: the dataset as downloaded from visuallocalization.net
version: auto             # aachen: 1.0 (NVM model) | 1.1 (COLMAP model) | auto (1.1 when 3D-models/aachen_v_1_1 exists)
nvm_model: 0              # aachen 1.0: which model of a multi-model NVM file
slice: null               # cmu: the slice number (2-25)
out: ???
