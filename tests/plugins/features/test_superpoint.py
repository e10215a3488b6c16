"""SuperPoint against the official demo frontend (../shared/reference/superpoint_parity.npz)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import MissingWeightsError
from semloc.core.types import Image
from semloc.plugins.features.superpoint import SuperPointConf, SuperPointNet, frontend, grid_nms, load_superpoint


def test_state_dict_equals_manifest(shared):
    want = [(k, tuple(s)) for k, s, _ in json.loads((shared / "reference" / "superpoint.keys.json").read_text())]
    assert sorted((k, tuple(v.shape)) for k, v in SuperPointNet().state_dict().items()) == sorted(want)


@pytest.mark.parametrize("align", [False, True])
def test_parity_with_the_official_frontend(shared, align):
    ref = np.load(shared / "reference" / "superpoint_parity.npz")
    net = load_superpoint(shared / "reference" / "superpoint_random.pth")
    image = ref["image"][0, 0]
    with torch.no_grad():
        semi, desc = net(torch.from_numpy(ref["image"]))
    assert np.allclose(semi.numpy(), ref["semi"], atol=1e-5) and np.allclose(desc.numpy(), ref["desc_raw"], atol=1e-6)
    pts, d, heat = frontend(net, image, SuperPointConf(align_corners=align), torch.device("cpu"))
    assert np.allclose(heat, ref["heatmap"], atol=1e-7)
    assert pts.shape == ref["keypoints"].shape == (3, 1470)
    assert np.all(np.diff(pts[2]) <= 0)   # by descending score, as the official frontend
    # the same keypoints; compared in (x, y) order, since keypoints whose scores tie to float32 rounding
    # (2e-8 apart, measured) may swap places between CPUs
    ours, theirs = np.lexsort(pts[1::-1]), np.lexsort(ref["keypoints"][1::-1])
    assert np.array_equal(pts[:2, ours], ref["keypoints"][:2, theirs])
    assert np.allclose(pts[2, ours], ref["keypoints"][2, theirs], atol=1e-6)
    key = "descriptors_align_corners_true" if align else "descriptors"
    assert np.allclose(d[:, ours], ref[key][:, theirs], atol=1e-5)


def test_parity_with_the_official_frontend_and_weights_on_real_photos(shared):
    """The official demo frontend with the official superpoint_v1.pth on three real photos (the authors' code run
    by tests/fixtures/official/make_superpoint_parity.py): the same keypoints, scores and descriptors; and on
    graf 1-3 at least the correct matches of the demo's own two-way matching (nn_thresh 0.7)."""
    from pathlib import Path

    import cv2

    ref = np.load(Path(__file__).parents[2] / "fixtures" / "official" / "superpoint_v1_parity.npz")
    weights = shared / "reference" / "official_weights" / "magicleap_superpoint" / "superpoint_v1.pth"
    net = load_superpoint(weights)
    for i, rel in enumerate(ref["images"]):
        gray = cv2.imread(str(shared / str(rel)), cv2.IMREAD_GRAYSCALE)   # read as the demo reads it
        gray = cv2.resize(gray, (640, 480), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        pts, desc, _ = frontend(net, gray, SuperPointConf(), torch.device("cpu"))
        want = ref[f"pts{i}"]
        assert pts.shape == want.shape and pts.shape[1] > 500, rel
        ours, theirs = np.lexsort(pts[1::-1]), np.lexsort(want[1::-1])
        assert np.array_equal(pts[:2, ours], want[:2, theirs]), rel
        assert np.allclose(pts[2, ours], want[2, theirs], atol=1e-6), rel
        first = {tuple(p): j for j, p in enumerate(want[:2, :64].T)}      # the stored descriptors: the demo's first 64
        mine = {tuple(p): j for j, p in enumerate(pts[:2].T)}
        cols = [mine[k] for k in first]
        assert np.allclose(desc[:, cols], ref[f"desc{i}"][:, list(first.values())], atol=1e-5), rel
    graf = shared / "data" / "oxford_affine_graf"
    sp = semloc.create("features", "superpoint", weights=str(weights), max_keypoints=0)
    f1, f3 = (sp.extract(Image(f"img{i}.ppm", cv2.cvtColor(cv2.imread(str(graf / f"img{i}.ppm")), cv2.COLOR_BGR2RGB))) for i in (1, 3))
    m = semloc.create("matcher", "nearest_neighbor", max_distance=0.7).match(f1, f3)
    p = np.c_[f1.keypoints[m.indices[:, 0]] - 0.5, np.ones(len(m.indices))] @ np.loadtxt(graf / "H1to3p").T
    got = int((np.linalg.norm(p[:, :2] / p[:, 2:] - (f3.keypoints[m.indices[:, 1]] - 0.5), axis=1) < 3).sum())
    assert got >= int(ref["graf13_correct"]) > 200, (got, int(ref["graf13_correct"]))   # 278 and 278 measured


def test_nms_keeps_the_strongest_of_a_cluster():
    pts = np.array([[10, 12, 30, 11], [10, 11, 30, 16], [0.5, 0.9, 0.7, 0.8]], float)
    out = grid_nms(pts, 40, 40, 4)
    assert out[:2].T.tolist() == [[12, 11], [11, 16], [30, 30]]  # (10,10) is within 4 px of (12,11)


def test_plugin_shapes_and_missing_weights(shared):
    with pytest.raises(MissingWeightsError, match=r"features.superpoint.weights=.*superpoint_v1.pth"):
        semloc.create("features", "superpoint")
    sp = semloc.create("features", "superpoint", weights=str(shared / "reference" / "superpoint_random.pth"), max_keypoints=100)
    rgb = np.load(shared / "reference" / "r2d2_parity.npz")["image_rgb_uint8"]
    f = sp.extract(Image("x.png", rgb))
    assert len(f) == 100 and f.dim == 256 and f.kind == "superpoint" and np.all(np.diff(f.scores) <= 0)
