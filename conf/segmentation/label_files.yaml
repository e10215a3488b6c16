# Label maps read from DATASET/semantics/ (segmented offline). On the synthetic world these are the
# ground truth: an oracle, and every output says so.
name: label_files
root: ${dataset.path}
oracle: true
