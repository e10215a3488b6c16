# The dense semantic map from images: SfM points (the dataset's, or triangulated with its known poses),
# PatchMatch MVS per database image (torch; CPU or CUDA), the paper's filter (a depth is kept when at
# least min_views neighbour depth maps agree within tau), then the semantic fusion of map=depth.
# every option and its default: plugins/mapping/mvs/builder.py (MVSSemanticMap.Conf)
defaults:
  - /_defaults/map/mvs@_here_
  - _self_
name: mvs
patchmatch:
  device: ${device}
