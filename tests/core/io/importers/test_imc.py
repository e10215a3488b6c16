"""The Image Matching Challenge's ground truth imported, with a held-out query."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import importers
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def test_imc_ground_truth_imports_with_a_held_out_query(shared, tmp_path):
    """hloc's Sacre Coeur with its Image Matching Challenge calibration files: 10 photos at their poses; one
    held out becomes a query with its pose as ground truth. SOURCE.md's check: the median distance between
    camera centres is about 6.8 units."""
    root = shared / "data" / "hloc_sacre_coeur"
    held = "02928139_3448003521.jpg"
    out = importers.import_imc(root / "ground_truth", root / "mapping", tmp_path / "sc", holdout=[held])
    ds = Dataset.open(out)
    assert len(ds.database) == 9 and [q.name for q in ds.queries] == [held]
    centres = np.array([r.cam_from_world.center for r in ds.database] + [ds.query_ground_truth()[held].center])
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(10, 1)]
    assert 5.5 < np.median(d) < 8.0
    q = ds.queries[0].camera
    assert (q.model, q.width, q.height) == ("PINHOLE", *cv2.imread(str(root / "mapping" / held)).shape[1::-1])
    assert np.allclose(q.params, [1238.80078, 1238.80078, 390.0, 531.5], atol=1e-3)     # K of its file, printed by h5py
    with pytest.raises(DatasetError, match="not images of the model"):
        importers.import_imc(root / "ground_truth", root / "mapping", tmp_path / "x", holdout=["nope.jpg"])
    with pytest.raises(DatasetError, match="no calibration_"):
        importers.import_imc(root / "mapping", root / "mapping", tmp_path / "y")
