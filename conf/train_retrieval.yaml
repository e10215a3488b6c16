# semloc train-retrieval data=[WORLD,...] val=[WORLD,...] out=DIR [overrides]
# Trains NetVLAD (MobileNetV2 encoder of the shipped segmenter, NetVLAD layer, PCA-whitening) with the
# paper's triplet loss; positives and negatives from the worlds' ground-truth poses (queries_gt.txt),
# every query condition against its world's database. `val` worlds are held out for the recall@k report
# and the choice of the epoch. Options: plugins/retrieval/netvlad_train.py, TrainConf.
data: ???
val: []
out: ???
init: semloc:synth_night    # segmenter whose encoder starts the backbone (null = random)
width_mult: 0.5
output_stride: 16
clusters: 64
resize_max: 320             # longer image side, training and retrieval (conf/retrieval/netvlad_synth.yaml)
epochs: 12
batch_size: 4               # queries per step, each with its best positive and `negatives` hardest negatives
negatives: 10
margin: 0.1
lr: 1.0e-4
weight_decay: 1.0e-4
freeze_until: 4             # encoder blocks kept as initialized
pos_distance: 10.0          # potential positives: within 10 m and 45 degrees
pos_angle: 45.0
neg_distance: 25.0          # negatives: farther than 25 m or turned more than 90 degrees
neg_angle: 90.0
color_aug: 0.5
whiten_dim: 256             # PCA-whitening components (0 = none)
kmeans_images: 60
seed: 0
device: cpu
num_threads: null
resume: true                # continue from OUT/last.pt when it exists (same config)
