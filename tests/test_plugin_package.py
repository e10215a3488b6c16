"""A plugin package written as the README says is picked up by a real `pip install`, with no change to semloc."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

FIXTURE = Path(__file__).parent / "fixtures" / "semloc-example-plugin"

SCRIPT = r"""
import numpy as np, semloc
from semloc.core.types import Image
cfg = semloc.compose("localize", ["features=[sift,grid_patches]", "features.grid_patches.step=8"])
feats = semloc.build_features(cfg.features)
f = feats["grid_patches"].extract(Image("a.png", np.zeros((32, 40, 3), np.uint8)))
print(len(f), f.descriptors.shape[1])
"""


@pytest.mark.slow
def test_pip_installed_plugin_is_discovered(tmp_path):
    target = tmp_path / "site"
    pip = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--target", str(target), str(FIXTURE)],
        capture_output=True, text=True,
    )
    assert pip.returncode == 0, pip.stderr
    env = {**os.environ, "PYTHONPATH": str(target)}
    listing = subprocess.run([sys.executable, "-m", "semloc.cli", "plugins"], capture_output=True, text=True, env=env)
    assert listing.returncode == 0, listing.stderr
    rows = [l.split()[:3] for l in listing.stdout.splitlines()]
    assert ["features", "grid_patches", "semloc-example-plugin"] in rows
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["12", "16"]  # rows 4,12,20 x cols 4,12,20,28 at step 8 on 32x40; 4x4 patches
    off = subprocess.run([sys.executable, "-m", "semloc.cli", "plugins"], capture_output=True, text=True,
                         env={**env, "SEMLOC_DISABLE_PLUGIN_AUTOLOAD": "1"})
    assert "grid_patches" not in off.stdout and " sift " in off.stdout
