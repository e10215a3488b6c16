# semloc train-features data=[WORLD,...] val=[WORLD,...] out=DIR [overrides]
# Trains SuperPoint (official layout: features.superpoint.weights reads OUT/model.pt) on synthetic worlds:
# pairs of a database image and a query of any condition (or another database image) at the same place,
# correspondences from depth and poses, detector labels from the database image's corners warped into the
# other view. `val` worlds are held out (repeatability, matching precision per condition). Options:
# plugins/features/superpoint_train.py, TrainConf.
model: superpoint
data: ???
val: []
out: ???
init: null                  # a SuperPoint state dict to fine-tune (null = from scratch)
crop: [160, 224]            # H, W of the training crops (multiples of 8)
pairs_per_epoch: 480
epochs: 10
batch_size: 4               # pairs per step
lr: 1.0e-3
corners: 600                # Shi-Tomasi corners per database image (detector labels)
corner_quality: 0.01
corner_distance: 4
pos_distance: 10.0          # pairs: within 10 m and 45 degrees
pos_angle: 45.0
db_pairs: 0.25              # share of database-database pairs
lambda_d: 250.0             # the paper's descriptor hinge loss
pos_margin: 1.0
neg_margin: 0.2
desc_weight: 1.0
occlusion_tol: 0.03
eval_px: 3.0
eval_pairs: 40
seed: 0
device: cpu
num_threads: null
resume: true                # continue from OUT/last.pt when it exists (same config)
