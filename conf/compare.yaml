# semloc compare pipeline=[hybrid,hybrid_no_semantic,sift,...] dataset.path=DATASET out=RESULTS
# Every other override applies to every pipeline. Stages with the same config are built once.
defaults:
  - common
  - _self_
pipelines: [default]
threshold_sets: [official]       # official: each condition at its benchmark's set (Aachen night: aachen_night); or benchmark, aachen_night
out: ???
ablate_semantic: false   # also a NAME_no_semantic row per semantic pipeline: the same map and matches, uniform RANSAC
report: true             # also write OUT/report/ (semloc report): recall and time charts, every query of every pipeline
