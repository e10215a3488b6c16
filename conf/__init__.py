"""The Hydra config tree, found by Hydra as pkg://semloc.conf."""
