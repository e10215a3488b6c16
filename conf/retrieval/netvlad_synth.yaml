# NetVLAD trained by semloc on synthetic worlds (`semloc train-retrieval`, README "Shipped models"):
# the shipped segmenter's MobileNetV2 x0.5 encoder, NetVLAD (64 clusters), PCA-whitening.
# For synthetic worlds only: it has never seen a real photograph.
name: netvlad
weights: semloc:netvlad_synth
whiten: true
resize_max: 320
