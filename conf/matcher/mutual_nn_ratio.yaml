# Mutual nearest neighbours with Lowe's ratio test (SIFT; 0.9 for SuperPoint in the paper).
name: nearest_neighbor
mutual: true
ratio_test: 0.8
