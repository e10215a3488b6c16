# The paper: every 2D-3D match inherits its retrieved image's semantic score.
# every option and its default: plugins/scoring/consistency.py (ImageConsistency.Conf)
defaults:
  - /_defaults/scorer/image_consistency@_here_
  - _self_
name: image_consistency
