# semloc localize dataset.path=DATASET map_dir=MAP out=RESULTS [pipeline=NAME]
defaults:
  - common
  - _self_
map_dir: ???
out: ???                  # RESULTS folder: poses.txt, results.json
submission: null          # aachen | robotcar | cmu: also RESULTS/submission_<benchmark>.txt, named for its upload page
