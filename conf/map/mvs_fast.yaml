# map=mvs at half the images' resolution with one geometric round instead of two: the map from images in
# 28 % of the time, for 5 points of recall (docs/speed.md, default world: 6.0 min against 21.7 min,
# 76.7 / 50.0 % all / night against 81.7 / 58.3 with semantic weighting); not the paper's (its PatchMatch
# runs at full resolution): results are flagged "MVS at scale 0.5".
# every option and its default: plugins/mapping/mvs/builder.py (MVSSemanticMap.Conf)
defaults:
  - mvs
  - _self_
patchmatch:
  scale: 0.5
  geom_iterations: 1
