# semloc import kapture mapping=DIR [query=DIR] out=DATASET
# semloc import colmap model=SPARSE images=DIR out=DATASET
format: ???               # kapture | colmap
mapping: null             # kapture: the folder holding sensors/ of the mapping (database) images
query: null               # kapture: the folder holding sensors/ of the queries (their poses become ground truth)
model: null               # colmap: sparse model folder (cameras/images/points3D .txt or .bin)
images: null              # colmap: image folder
prefix: ["", ""]          # prepended to database and query image names
out: ???
