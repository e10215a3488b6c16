"""Aachen Day-Night v1.0 (NVM) and v1.1 (COLMAP) on the excerpt in ../shared/data, and the VisualSFM NVM conventions."""
from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import colmap_model, dataset, importers, nvm
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def _kapture_tracks(root):
    """{point index: sorted (image, x, y)} of a kapture reconstruction (observations + keypoints)."""
    rec = root / "reconstruction"
    kpts = {}
    for f in (rec / "keypoints" / "sift").rglob("*.kpt"):
        kpts[f.relative_to(rec / "keypoints" / "sift").as_posix()[:-4]] = np.fromfile(f, np.float64).reshape(-1, 2)
    out = {}
    for r in importers.layout.rows(rec / "observations.txt"):
        pairs = r[2:]
        out[int(r[0])] = sorted((pairs[i], *np.round(kpts[pairs[i]][int(pairs[i + 1])], 3)) for i in range(0, len(pairs), 2))
    return out


def test_aachen_v10_nvm_import_agrees_with_the_kapture_version_of_the_excerpt(shared, tmp_path):
    root = shared.joinpath(*AACHEN)
    ds = Dataset.open(importers.import_aachen(root, tmp_path / "a"))
    kap = {im.name: im for im in importers.read_kapture(root / "kapture" / "training")}
    db = {r.name: r for r in ds.database}
    assert set(db) == set(kap) == {"db/1045.jpg", "db/4446.jpg", "db/1135.jpg"}
    for name, r in db.items():
        k = kap[name]
        assert (r.camera.model, r.camera.width, r.camera.height) == (k.camera.model, k.camera.width, k.camera.height)
        np.testing.assert_allclose(r.camera.params, k.camera.params, rtol=1e-6)
        np.testing.assert_allclose(r.cam_from_world.matrix, k.cam_from_world.matrix, atol=1e-5)
        assert ds.image(name).pixels.shape[:2] == (r.camera.height, r.camera.width)
    kxyz = np.loadtxt(root / "kapture" / "training" / "reconstruction" / "points3d.txt", delimiter=",")
    np.testing.assert_allclose(ds.model.xyz, kxyz[:, :3], atol=1e-6)
    np.testing.assert_array_equal(ds.model.rgb, kxyz[:, 3:].astype(np.uint8))
    # every observation keeps its image and pixel measurement
    names = {iid: im.name for iid, im in ds.model.images.items()}
    ours = {k: sorted((names[int(i)], *np.round(ds.model.images[int(i)].points2d[int(j)], 3)) for i, j in track)
            for k, track in enumerate(ds.model.tracks)}
    assert ours == _kapture_tracks(root / "kapture" / "training")
    # queries keep the list's names, intrinsics, and their condition from the list's file name
    assert [q.name for q in ds.queries] == [q.name for q in dataset.read_queries(root / "queries" / "day_time_queries_with_intrinsics.txt")]
    assert {q.condition for q in ds.queries} == {"day"}
    assert ds.queries[2].camera.model == "SIMPLE_RADIAL" and ds.queries[2].camera.width == 1024


def _aachen_copy(root, tmp_path, nvm_file=None):
    """An Aachen layout in tmp_path linking to the excerpt's images and queries."""
    out = tmp_path / "aachen"
    (out / "3D-models").mkdir(parents=True)
    for sub in ("images_upright", "queries"):
        os.symlink(root / sub, out / sub)
    if nvm_file is not None:
        os.symlink(nvm_file, out / "3D-models" / "aachen_cvpr2018_db.nvm")
    return out


def test_multi_model_nvm_reads_each_model_in_its_own_indices(shared, tmp_path):
    root = shared.joinpath(*AACHEN)
    models = nvm.read_nvm(root / "3D-models" / "aachen_two_parts.nvm")
    assert [len(m.cameras) for m in models] == [2, 1] and [len(m.xyz) for m in models] == [3, 2]
    assert models[1].cameras[0].name == "db/1135.jpg" and all((t[:, 0] == 0).all() for t in models[1].tracks)
    src = _aachen_copy(root, tmp_path, root / "3D-models" / "aachen_two_parts.nvm")
    ds = Dataset.open(importers.import_aachen(src, tmp_path / "b", "1.0", nvm_model=1))
    assert [r.name for r in ds.database] == ["db/1135.jpg"] and len(ds.model.xyz) == 2
    with pytest.raises(DatasetError, match="holds 2 model"):
        importers.import_aachen(src, tmp_path / "c", "1.0", nvm_model=2)
    (tmp_path / "bad.nvm").write_text("NVM_V3\n\n2\ndb/1045.jpg 1084.59 1 0 0\n")
    with pytest.raises(DatasetError, match="malformed NVM"):
        nvm.read_nvm(tmp_path / "bad.nvm")


def test_aachen_v11_reads_the_colmap_model(shared, tmp_path):
    root = shared.joinpath(*AACHEN)
    v10 = Dataset.open(importers.import_aachen(root, tmp_path / "v10"))
    src = _aachen_copy(root, tmp_path)
    colmap_model.write_binary(v10.model, src / "3D-models" / "aachen_v_1_1")
    v11 = Dataset.open(importers.import_aachen(src, tmp_path / "v11"))      # auto: the v1.1 folder exists
    for a, b in zip(v10.database, v11.database):
        assert a.name == b.name and np.array_equal(a.camera.params, b.camera.params)
        np.testing.assert_allclose(a.cam_from_world.matrix, b.cam_from_world.matrix, atol=1e-12)
    with pytest.raises(DatasetError, match="aachen_v_1_1 is missing"):
        importers.import_aachen(root, tmp_path / "x", "1.1")


def test_visualsfm_nvm_conventions_reproject_the_sceaux_points(shared):
    """Measurements are pixels from the top-left corner and k' = -k: the VisualSFM example of Sceaux
    reprojects through the imported COLMAP cameras with a sub-pixel median error."""
    root = shared / "data" / "sceaux_castle"
    m = nvm.read_nvm(root / "reconstructions_sbcv" / "VisualSFM_example.nvm")[0]
    cams = {}
    for c in m.cameras:
        h, w = cv2.imread(str(root / c.name), cv2.IMREAD_GRAYSCALE).shape
        cams[c.name] = nvm.nvm_camera(c, w, h)
    model = nvm.to_colmap(m, cams)
    err = []
    for k, track in enumerate(model.tracks):
        for iid, j in track:
            im = model.images[int(iid)]
            uv = model.cameras[im.camera_id].project(im.cam_from_world.transform(model.xyz[k][None]))[0]
            err.append(np.linalg.norm(uv - im.points2d[int(j)]))
    print(f"\nSceaux NVM: {len(err)} observations, median reprojection {np.median(err):.2f} px")
    assert len(err) > 30000 and np.median(err) < 1.0
