# map=mvs at half the images' resolution with one geometric round instead of two, and the filter loosened to
# suit it (tau 0.02 instead of the paper's 0.01, neighbour depths read bilinearly): the map from images in 28 %
# of the time (docs/speed.md, default world: 6.0 min against 21.7 min) for 2-3 points of recall (mean over
# 8 RANSAC seeds, all / night: 78.5 / 56.3 % against map=mvs's 80.4 / 59.4; over 4 seeds, half resolution
# with the paper's filter 77.5 / 52.1). Not the paper's: results are flagged "MVS at scale 0.5", "MVS filter".
# every option and its default: plugins/mapping/mvs/builder.py (MVSSemanticMap.Conf)
defaults:
  - mvs
  - _self_
patchmatch:
  scale: 0.5
  geom_iterations: 1
  tau: 0.02
  filter_sample: bilinear
