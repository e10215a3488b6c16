# RootSIFT (Arandjelovic & Zisserman 2012): SIFT compared with the Hellinger kernel.
# every option and its default: plugins/features/sift.py (RootSIFT.Conf)
defaults:
  - /_defaults/features/rootsift@rootsift
  - _self_
rootsift:
  name: rootsift
  max_keypoints: 4096
  matcher: {ratio_test: 0.8}
