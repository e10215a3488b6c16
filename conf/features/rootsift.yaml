# RootSIFT (Arandjelovic & Zisserman 2012): SIFT compared with the Hellinger kernel.
rootsift:
  name: rootsift
  max_keypoints: 8192
  contrast_threshold: 0.01
