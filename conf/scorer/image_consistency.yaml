# The paper: every 2D-3D match inherits its retrieved image's semantic score.
name: image_consistency
