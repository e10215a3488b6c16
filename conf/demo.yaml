# semloc demo [preset=tiny|default] [out=RESULTS] [pipeline=NAME]
defaults:
  - common
  - _self_
preset: default
out: semloc_demo          # world, map and results go under this folder
