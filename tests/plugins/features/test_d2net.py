"""D2-Net: the official state-dict layout, soft-detection score by hand, hard detection of a built peak."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import MissingWeightsError
from semloc.core.types import Image
from semloc.plugins.features.d2net import D2NetModel, hard_detections, load_d2net, soft_detection_score


def test_state_dict_equals_manifest_and_official_layout_loads(shared, tmp_path):
    want = [(k, tuple(s)) for k, s, _ in json.loads((shared / "reference" / "d2net.keys.json").read_text())]
    model = D2NetModel()
    assert [(k, tuple(v.shape)) for k, v in model.state_dict().items()] == want
    torch.manual_seed(0)
    torch.save({"model": D2NetModel().state_dict()}, tmp_path / "d2_tf.pth")
    loaded = load_d2net(tmp_path / "d2_tf.pth")
    assert torch.equal(loaded.state_dict()["dense_feature_extraction.model.21.weight"],
                       torch.load(tmp_path / "d2_tf.pth")["model"]["dense_feature_extraction.model.21.weight"])


def test_soft_detection_score_by_hand():
    """Eq. (3)-(5) of the paper computed pixel by pixel with loops, against the vectorized score."""
    rng = np.random.default_rng(0)
    fmap = rng.random((2, 4, 5)).astype(np.float32) * 3 - 0.5  # some negatives: ReLU'd away
    x = np.maximum(fmap, 0)
    e = np.exp(x / x.max())
    c, h, w = x.shape
    ref = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            best = 0.0
            for k in range(c):
                window = sum(e[k, a, b] if 0 <= a < h and 0 <= b < w else 1.0
                             for a in range(i - 1, i + 2) for b in range(j - 1, j + 2))
                alpha = e[k, i, j] / window
                beta = x[k, i, j] / x[:, i, j].max()
                best = max(best, alpha * beta)
            ref[i, j] = best
    ref /= ref.sum()
    got = soft_detection_score(torch.from_numpy(fmap)[None])[0].numpy()
    assert np.allclose(got, ref, rtol=1e-5, atol=1e-7)
    assert math.isclose(float(got.sum()), 1.0, rel_tol=1e-5)


def test_hard_detection_finds_a_built_peak():
    y, x = torch.meshgrid(torch.arange(20.0), torch.arange(20.0), indexing="ij")
    blob = torch.exp(-((y - 8) ** 2 + (x - 11) ** 2) / 4.0)
    fmap = torch.stack([blob, 0.5 * blob.flip(0)])[None]
    det = hard_detections(fmap)
    pos = torch.nonzero(det[0]).tolist()
    # each blob's peak is detected in the channel that dominates there, and nothing else is
    assert sorted(pos) == [[0, 8, 11], [1, 11, 11]]


def test_extraction_shapes_and_missing_weights(tmp_path):
    with pytest.raises(MissingWeightsError, match=r"features.d2net.weights=.*d2_tf.pth"):
        semloc.create("features", "d2net")
    torch.manual_seed(0)
    torch.save({"model": D2NetModel().state_dict()}, tmp_path / "d2.pth")
    rng = np.random.default_rng(0)
    rgb = (rng.random((64, 80, 3)) * 255).astype(np.uint8)
    for multiscale in (False, True):
        f = semloc.create("features", "d2net", weights=str(tmp_path / "d2.pth"), multiscale=multiscale).extract(Image("a", rgb))
        assert f.dim == 512 and len(f) > 0 and np.all((f.keypoints >= 0) & (f.keypoints <= [80, 64]))
        assert np.allclose(np.linalg.norm(f.descriptors, axis=1), 1, atol=1e-5)
