# map=mvs at half the images' resolution with one geometric round instead of two, the filter loosened to suit
# it (tau 0.02 instead of the paper's 0.01, neighbour depths read bilinearly) and the depth interpolated at the
# camera's pixels: the map from images in under a third of the time (docs/speed.md, default world: 6.0-6.7 min
# against 21.7 min, 2.65-3.23x hloc's map) for 1.5 / 3.1 points of recall (mean over 8 RANSAC seeds, all / night: 79.0 / 56.3 %
# against map=mvs's 80.4 / 59.4). Not the paper's: results are flagged "MVS at scale 0.5", "MVS filter ...",
# "MVS upsample bilinear".
# every option and its default: plugins/mapping/mvs/builder.py (MVSSemanticMap.Conf)
defaults:
  - mvs
  - _self_
patchmatch:
  scale: 0.5
  geom_iterations: 1
  tau: 0.02
  filter_sample: bilinear
  upsample: bilinear
