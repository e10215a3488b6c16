# The sparse semantic map: labels on the SfM points of DATASET/sparse (needs points3D with tracks).
name: sparse
min_track_length: 2
min_cone_deg: 5.0
