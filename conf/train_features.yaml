# semloc train-features [model=superpoint|d2net] data=[WORLD,...] val=[WORLD,...] out=DIR [overrides]
# Trains SuperPoint or D2-Net (official layouts: features.superpoint.weights / features.d2net.weights read
# OUT/model.pt) on synthetic worlds: pairs of a database image and a query of any condition (or another
# database image) at the same place, correspondences from depth and poses. `val` worlds are held out
# (repeatability, matching precision per condition). The model's own options sit under its name
# (superpoint.corners=300, d2net.safe_radius=3); plugins/features/{superpoint,d2net}_train.py, TrainConf.
model: superpoint
data: ???
val: []
out: ???
init: null                  # a state dict of the model to fine-tune (null = from scratch)
epochs: 10
pos_distance: 10.0          # pairs: within 10 m and 45 degrees
pos_angle: 45.0
db_pairs: 0.25              # share of database-database pairs
occlusion_tol: 0.03
eval_px: 3.0
seed: 0
device: cpu
num_threads: null
resume: true                # continue from OUT/last.pt when it exists (same config)
superpoint:
  crop: [160, 224]          # H, W of the training crops (multiples of 8)
  pairs_per_epoch: 480
  batch_size: 4             # pairs per step
  lr: 1.0e-3
  corners: 600              # Shi-Tomasi corners per database image (detector labels)
  corner_quality: 0.01
  corner_distance: 4
  lambda_d: 250.0           # the paper's descriptor hinge loss
  pos_margin: 1.0
  neg_margin: 0.2
  desc_weight: 1.0
  eval_pairs: 40
d2net:
  crop: [192, 192]          # H, W (multiples of 4; official 256 x 256)
  pairs_per_epoch: 160
  batch_size: 2
  lr: 1.0e-3                # official
  margin: 1.0               # official triplet margin
  safe_radius: 4            # feature pixels (official)
  eval_pairs: 20
  eval_keypoints: 2000
