# Every candidate pose scored on all matches with PoseLib's refinement rule: the default of
# weighted_ransac since issue 38 (docs/paper.md); this name is kept so that earlier commands run unchanged.
defaults:
  - weighted_ransac
  - _self_
