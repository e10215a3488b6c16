# SIFT (Lowe 2004), OpenCV. The option key (`sift`) labels this feature kind in maps and results.
sift:
  name: sift
  max_keypoints: 4096
  contrast_threshold: 0.01
  matcher: {ratio_test: 0.8}      # this kind's matcher options, merged over the `matcher` group
