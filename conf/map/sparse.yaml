# The sparse semantic map: labels on the SfM points of DATASET/sparse (needs points3D with tracks).
name: sparse
min_track_length: 2
min_cone_deg: 5.0                 # floor of the mean cone (localize.visibility=mean_cone); the paper's cone has none
