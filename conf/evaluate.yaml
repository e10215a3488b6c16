# semloc evaluate dataset.path=DATASET out=RESULTS   (reads RESULTS/poses.txt, writes RESULTS/eval.json)
defaults:
  - dataset: benchmark
  - _self_
out: ???
