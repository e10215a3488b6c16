# semloc compare pipelines=[default,...] dataset.path=DATASET out=RESULTS
defaults:
  - common
  - _self_
pipelines: [default]
map_dir: ???
out: ???
