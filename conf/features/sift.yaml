# SIFT (Lowe 2004), OpenCV. The option key (`sift`) labels this feature kind in maps and results.
# every option and its default: plugins/features/sift.py (SIFT.Conf)
defaults:
  - /_defaults/features/sift@sift
  - _self_
sift:
  name: sift
  max_keypoints: 4096
  matcher: {ratio_test: 0.8}      # this kind's matcher options, merged over the `matcher` group
