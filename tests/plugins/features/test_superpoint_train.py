"""`semloc train-features` (SuperPoint): the ground-truth warp and the losses checked by hand, pairs from
poses, deterministic resume, and the exported file read by the official loader."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import SemlocError
from semloc.core.types import Camera, Pose
from semloc.plugins.features import superpoint_train as T

SMALL = dict(crop=[64, 96], pairs_per_epoch=4, batch_size=2, epochs=2, corners=200, eval_pairs=3)


def _cam(w=64, h=48, f=100.0) -> Camera:
    return Camera("PINHOLE", w, h, np.array([f, f, w / 2, h / 2]))


def test_warp_of_a_fronto_parallel_plane_is_the_hand_computed_shift():
    cam = _cam()
    a = Pose.identity()
    b = Pose(np.array([1.0, 0, 0, 0]), np.array([-1.0, 0, 0]))   # centre at x = +1 m
    depth = np.full((48, 64), 10.0, np.float32)
    uv, ok = T.warp(depth, cam, a, depth, cam, b, 0.03)
    # u_B = f (x - 1) / z + cx = u_A - f / z = u_A - 10 px; v unchanged
    v, u = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(uv[..., 0], u + 0.5 - 10, atol=1e-4)
    np.testing.assert_allclose(uv[..., 1], v + 0.5, atol=1e-4)
    assert ok[:, 10:].all() and not ok[:, :10].any()              # the first 10 columns fall outside B
    occluded = depth.copy()
    occluded[:, 30:40] = 5.0                                      # something nearer than the plane in B
    _, ok2 = T.warp(depth, cam, a, occluded, cam, b, 0.03)
    assert not ok2[:, 40:50].any() and ok2[:, 10:40].all() and ok2[:, 50:].all()
    sky = depth.copy()
    sky[:5] = 0                                                    # no depth in A: never visible
    assert not T.warp(sky, cam, a, depth, cam, b, 0.03)[1][:5].any()


def test_cell_labels_are_superpoints_65_classes():
    rng = np.random.default_rng(0)
    lab = T.cell_labels(np.array([[10.5, 3.5], [200.0, 3.0]]), 16, 24, rng)   # the second lies outside
    want = np.full((2, 3), 64)
    want[0, 1] = 3 * 8 + 2       # array index (x 10, y 3) -> cell (0, 1), position (row 3, col 2)
    np.testing.assert_array_equal(lab, want)


def test_descriptor_loss_by_hand():
    conf = T.TrainConf(data=["x"], lambda_d=2.0, pos_margin=1.0, neg_margin=0.2)
    # 1 x 2 cells; A's cell 0 lands on B's cell 0 centre, A's cell 1 is invalid
    da = torch.tensor([[[1.0, 0.0]], [[0.0, 1.0]]])               # (D=2, 1, 2): cell0 = (1, 0)
    db = torch.tensor([[[0.6, 1.0]], [[0.8, 0.0]]])               # B cell0 = (0.6, 0.8), cell1 = (1, 0)
    target = torch.tensor([[3.5, 4.5], [100.0, 100.0]])            # 1 px from B's cell 0, 9 px from cell 1
    valid = torch.tensor([True, False])
    # pair (a0, b0): positive, 2 * max(0, 1 - 0.6) = 0.8; pair (a0, b1): negative (9 px > 8), max(0, 1 - 0.2) = 0.8
    assert T.descriptor_loss(da, db, target, valid, conf).item() == pytest.approx((0.8 + 0.8) / 2)


@pytest.fixture(scope="module")
def held_out_copy(tiny_world, tmp_path_factory):
    dst = tmp_path_factory.mktemp("val") / "tiny"
    shutil.copytree(tiny_world, dst)
    return dst


def test_pairs_see_the_same_place_and_the_warp_agrees_with_the_written_labels(tiny_world):
    """The world's label maps were written at generation time: a pixel of A that the warp calls visible in B
    must carry the same class in B's label map, and a query's ray-cast depth is zero exactly on its sky."""
    from semloc.core import labels as L
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(tiny_world)
    views, pairs = T.load_world(str(tiny_world), T.TrainConf(data=["x"]))
    assert pairs and {p.condition for p in pairs} >= {"db", "night", "day"}
    for v in views:
        if v.condition != "db":
            np.testing.assert_array_equal(v.depth == 0, ds.semantics(v.name) == L.ID["sky"])
    agree = []
    for p in pairs[::3]:
        a, b = views[p.a], views[p.b]
        assert a.condition == "db" and np.linalg.norm(a.pose.center - b.pose.center) <= 10
        uv, ok = T.warp(a.depth, a.camera, a.pose, b.depth, b.camera, b.pose, 0.03)
        la, lb = ds.semantics(a.name), ds.semantics(b.name)
        col, row = np.floor(uv[ok]).astype(int).T
        agree.append(np.mean(la[ok] == lb[row, col]))
    # measured (2026-12-17, 38 pairs): median 0.997, lowest 0.994 (class boundaries and a session's own
    # cars and people); a warp off by a pose convention or a pixel-centre shift falls far below
    assert np.median(agree) >= 0.98 and np.min(agree) >= 0.95


@pytest.mark.slow
def test_resume_equals_an_uninterrupted_run_and_the_file_loads_officially(tiny_world, held_out_copy, tmp_path):
    torch.set_num_threads(1)
    def conf(out, **kw):
        return T.TrainConf(data=[str(tiny_world)], val=[str(held_out_copy)], out=str(out), **{**SMALL, **kw})
    whole = T.train(conf(tmp_path / "whole"))

    def interrupt(epoch, stats):
        if epoch == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        T.train(conf(tmp_path / "cut"), on_epoch_end=interrupt)
    resumed = T.train(conf(tmp_path / "cut"))
    a, b = whole["model"].state_dict(), resumed["model"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a) and whole["history"] == resumed["history"]
    report = json.loads((tmp_path / "cut" / "report.json").read_text())["held_out"]
    assert {"all", "night"} <= set(report) and 0 <= report["all"]["precision"] <= 1
    with pytest.raises(SemlocError, match="another training config"):
        T.train(conf(tmp_path / "cut", lr=1e-2))
    # the official loader (magicleap's layout, strict) reads the result through the plugin path
    sp = semloc.create("features", "superpoint", weights=str(tmp_path / "cut" / "model.pt"))
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(tiny_world)
    f = sp.extract(ds.image(ds.database[0].name))
    assert f.descriptors.shape[1] == 256
