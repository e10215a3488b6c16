# No segmentation: the map's points stay unlabelled and nothing is removed as dynamic. For runs with
# semantic=false localize.drop_dynamic_matches=false (build-map picks it by itself for such a run).
# every option and its default: plugins/segmentation/label_files.py (NoSegmentation.Conf)
defaults:
  - /_defaults/segmentation/none@_here_
  - _self_
name: none
