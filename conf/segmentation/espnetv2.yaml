# ESPNetv2 (s = 2.0) trained on Cityscapes by its authors (sacmehta/EdgeNets, MIT; 66.2 % mIoU on the
# Cityscapes test set by their count): a segmenter that has seen street photographs. The file is not on a
# package index: `semloc weights get=espnetv2_city source=/path/to/espnetv2_s_2.0_city_1024x512.pth`.
# every option and its default: plugins/segmentation/espnetv2.py (ESPNetv2.Conf)
defaults:
  - /_defaults/segmentation/espnetv2@_here_
  - _self_
name: espnetv2
device: ${device}
