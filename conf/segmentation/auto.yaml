# The segmenter of a user who has only images: on a synthetic world (DATASET/synthetic.json) the model semloc
# trained on synthetic worlds (segmentation=synth), on real photos the authors' Cityscapes ESPNetv2
# (segmentation=espnetv2; `semloc weights get=espnetv2_city source=FILE`). Resolved when the config is composed
# and recorded in results.json (provenance.auto). Label files are read only by segmentation=label_files.
name: auto
