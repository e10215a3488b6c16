# semloc build-map dataset.path=DATASET map_dir=MAP [pipeline=NAME]
defaults:
  - common
  - _self_
map_dir: ???              # where the map is written (resumable; parts rebuilt only when their config changed)
