# SIFT (Lowe 2004), OpenCV. The option key (`sift`) labels this feature kind in maps and results.
sift:
  name: sift
  max_keypoints: 8192
  contrast_threshold: 0.01
