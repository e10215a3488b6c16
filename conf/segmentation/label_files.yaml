# Label maps read from DATASET/semantics/ (segmented offline). On the synthetic world these are the
# ground truth: an oracle, and every output says so.
# every option and its default: plugins/segmentation/label_files.py (LabelFiles.Conf)
defaults:
  - /_defaults/segmentation/label_files@_here_
  - _self_
name: label_files
root: ${dataset.path}
