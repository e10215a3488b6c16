# SuperPoint (DeTone et al. 2018), official demo frontend. features.superpoint.weights=/path/to/superpoint_v1.pth
superpoint:
  name: superpoint
  weights: ${oc.env:SEMLOC_SUPERPOINT_WEIGHTS,null}
  max_keypoints: 0                # every keypoint the demo frontend keeps (the paper's default extraction); N = the N strongest
  matcher: {ratio_test: 0.9}      # the paper's setting for SuperPoint
