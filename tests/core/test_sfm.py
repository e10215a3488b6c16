"""SfM through pycolmap (core.colmap): triangulation with known poses, incremental mapping from images."""
from __future__ import annotations

import os

import numpy as np
import pytest

from semloc.core import colmap, colmap_model


def test_triangulation_with_known_poses_matches_ground_truth_depth(tiny_world, tmp_path):
    from semloc.core.dataset import Dataset

    ds = Dataset.open(tiny_world)
    model = colmap.triangulate_known_poses(ds.model, tiny_world / "images", tmp_path, threads=2)
    assert len(model.xyz) > 100 and all(len(t) >= 2 for t in model.tracks)
    # poses held fixed: points reproject onto their keypoints, and lie near the true surfaces. The street's
    # forward-moving cameras (4 m apart, points 10-40 m away) leave several % of depth uncertainty at 0.4 px.
    errs, reproj = [], []
    for p, track in enumerate(model.tracks):
        for iid, p2d in track:
            im = model.images[int(iid)]
            rec = ds.record(im.name)
            x = rec.cam_from_world.transform(model.xyz[p][None])[0]
            uv = rec.camera.project(x[None])[0]
            reproj.append(np.linalg.norm(uv - im.points2d[int(p2d)]))
            gt = ds.depth(im.name)[int(uv[1]), int(uv[0])]
            if gt > 0:
                errs.append(abs(x[2] - gt) / gt)
    print(f"\n{len(model.xyz)} points, median reprojection {np.median(reproj):.2f} px, "
          f"median relative depth error {np.median(errs):.4f}")
    assert np.median(reproj) < 1.0 and np.median(errs) < 0.06
    assert {im.name for im in model.images.values()} == {r.name for r in ds.database}


def _similarity(src: np.ndarray, dst: np.ndarray):
    """Umeyama: s, R, t with dst ~ s R src + t."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (a ** 2).sum(1).mean()
    return s, R, md - s * R @ ms


def test_incremental_sfm_registers_every_image_and_agrees_with_the_reference_model(shared, tmp_path):
    """Sceaux castle, unknown poses: every image registered; after a similarity alignment the camera
    centres and orientations agree with the published COLMAP model of the same photos."""
    root = shared / "data" / "sceaux_castle"
    names = sorted(n for n in os.listdir(root / "images") if n.lower().endswith(".jpg"))
    ours = colmap.incremental_sfm(root / "images", names, tmp_path, threads=2, max_image_size=1000)
    ref = colmap_model.read_model(root / "reconstructions_sbcv" / "colmap_example_model_bin")
    mine = {im.name: im.cam_from_world for im in ours.images.values()}
    theirs = {im.name: im.cam_from_world for im in ref.images.values()}
    assert set(mine) == set(names) == set(theirs)
    a = np.array([mine[n].center for n in names])
    b = np.array([theirs[n].center for n in names])
    s, R, t = _similarity(a, b)
    extent = np.linalg.norm(b - b.mean(0), axis=1).max()
    pos = np.linalg.norm((s * a @ R.T + t) - b, axis=1) / extent
    rot = [np.degrees(np.arccos(np.clip((np.trace(theirs[n].R @ (mine[n].R @ R.T).T) - 1) / 2, -1, 1))) for n in names]
    print(f"\ncentres: max {pos.max():.4f} of the scene extent; rotations: max {max(rot):.3f} deg")
    assert pos.max() < 0.005 and max(rot) < 0.2   # measured 0.0004 and 0.08 deg


def test_round_trip_of_colmap_dense_depth_files(tmp_path):
    depth = np.random.default_rng(0).random((7, 11)).astype(np.float32)
    colmap_model.write_array(tmp_path / "x.geometric.bin", depth)
    assert np.array_equal(colmap_model.read_array(tmp_path / "x.geometric.bin"), depth)
