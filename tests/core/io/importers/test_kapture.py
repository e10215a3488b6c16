"""The kapture importer on real samples of ../shared/data (Maupertuis, the Virtual Gallery rig)."""
from __future__ import annotations

import numpy as np

from semloc.core.io import importers
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def test_kapture_and_colmap_versions_of_maupertuis_agree(shared, tmp_path):
    root = shared / "data" / "kapture_samples" / "maupertuis"
    a = Dataset.open(importers.import_kapture(root / "kapture", tmp_path / "k"))
    b = Dataset.open(importers.import_colmap(root / "colmap" / "reconstruction", root / "colmap" / "images", tmp_path / "c"))
    ra, rb = {r.name: r for r in a.database}, {r.name: r for r in b.database}
    assert set(ra) == set(rb) == {"00.jpg", "01.jpg", "02.jpg", "03.jpg"}
    for name in ra:
        ca, cb = ra[name].camera, rb[name].camera
        assert (ca.model, ca.width, ca.height) == (cb.model, cb.width, cb.height) and np.array_equal(ca.params, cb.params)
        np.testing.assert_allclose(ra[name].cam_from_world.matrix, rb[name].cam_from_world.matrix, atol=1e-9)
        assert a.image(name).pixels.shape == (1079, 1919, 3)
    assert len(b.model.xyz) > 0   # the COLMAP import keeps its 3D points


def test_virtual_gallery_rig_poses_and_query_ground_truth(shared, tmp_path):
    root = shared / "data" / "virtual_gallery_tutorial"
    ds = Dataset.open(importers.import_kapture(root / "mapping", tmp_path, root / "query", prefix=("mapping/", "query/")))
    assert len(ds.database) == 12 and len(ds.queries) == 4 and len(ds.query_ground_truth()) == 4
    by = {r.name: r for r in ds.database}
    c0 = by["mapping/training/gallery_light1_loop1/frames/rgb/camera_0/rgb_00223.jpg"].cam_from_world
    c1 = by["mapping/training/gallery_light1_loop1/frames/rgb/camera_1/rgb_00223.jpg"].cam_from_world
    # two cameras of a ring rig of radius 0.1 m, 60 degrees apart: 0.1 m between centres, 60 degrees between axes
    np.testing.assert_allclose(np.linalg.norm(c0.center - c1.center), 0.1, atol=1e-6)
    np.testing.assert_allclose(np.degrees(np.arccos(c0.R[2] @ c1.R[2])), 60.0, atol=1e-4)
    q = ds.queries[0]
    assert q.camera.model == "PINHOLE" and ds.image(q.name).pixels.shape == (1080, 1920, 3)
