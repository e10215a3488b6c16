# Mutual nearest neighbours, no ratio test (the paper's setting for R2D2 and D2-Net).
name: nearest_neighbor
mutual: true
ratio_test: null
