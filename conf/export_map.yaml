# semloc export-map MAP out=FILE.ply   (the dense semantic point cloud, coloured by Cityscapes class)
map_dir: ???              # a map built by `semloc build-map`
out: ???                  # the PLY to write: x y z, red green blue (Cityscapes palette), label (train id)
