# ESPNetv2 (s = 2.0) trained on Cityscapes by its authors (sacmehta/EdgeNets, MIT; 66.2 % mIoU on the
# Cityscapes test set by their count): a segmenter that has seen street photographs. The file is not on a
# package index: `semloc weights get=espnetv2_city source=/path/to/espnetv2_s_2.0_city_1024x512.pth`.
name: espnetv2
weights: official:espnetv2_city
input_size: [1024, 512]   # (W, H) the network sees, as its authors evaluate; null = the image's size rounded down to 32
device: ${device}
