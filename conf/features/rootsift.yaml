# RootSIFT (Arandjelovic & Zisserman 2012): SIFT compared with the Hellinger kernel.
rootsift:
  name: rootsift
  max_keypoints: 4096
  contrast_threshold: 0.01
  matcher: {ratio_test: 0.8}
