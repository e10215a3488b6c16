"""XFeat with the authors' checkpoint (../shared/reference/official_weights/verlab_xfeat/xfeat.pt)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import MissingWeightsError

from .conftest import correct_under_homography

WEIGHTS = "reference/official_weights/verlab_xfeat/xfeat.pt"


def test_correct_matches_on_graf_at_least_kornias_reference_call(shared, graf13):
    """The plugin against kornia's XFeat loaded as `XFeat.from_pretrained` loads it, same settings, both matched
    by kornia's mutual NN: correct matches (3 px under the true homography) at least as many."""
    import kornia.feature as KF

    im1, im3, H = graf13
    ref = KF.XFeat(top_k=4096, detection_threshold=0.05)
    ref.net.load_state_dict(torch.load(shared / WEIGHTS, map_location="cpu", weights_only=True))
    tensors = [torch.from_numpy(im.pixels.transpose(2, 0, 1).astype(np.float32) / 255.0)[None] for im in (im1, im3)]
    with torch.no_grad():
        r = [ref.eval().detectAndCompute(t)[0] for t in tensors]
    _, idx = KF.match_mnn(r[0]["descriptors"], r[1]["descriptors"])
    want = correct_under_homography(r[0]["keypoints"][idx[:, 0]].numpy(), r[1]["keypoints"][idx[:, 1]].numpy(), H)

    xfeat = semloc.create("features", "xfeat", weights=str(shared / WEIGHTS))
    f1, f3 = xfeat.extract(im1), xfeat.extract(im3)
    m = semloc.create("matcher", "nearest_neighbor").match(f1, f3)
    got = correct_under_homography(f1.keypoints[m.indices[:, 0]] - 0.5, f3.keypoints[m.indices[:, 1]] - 0.5, H)
    assert got >= want > 300, (got, want)      # 713 and 713 measured (of 1569 mutual NN)
    # keypoints: kornia's (pixel centres at integers) + 0.5, COLMAP's convention
    assert np.allclose(np.sort(f1.keypoints[:, 0]), np.sort(r[0]["keypoints"][:, 0].numpy() + 0.5), atol=1e-4)
    assert len(f1) == 4096 and f1.dim == 64 and f1.image_size == (800, 640) and np.all(np.diff(f1.scores) <= 0)


def test_weights_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(MissingWeightsError, match=r"official:xfeat after `semloc weights get=xfeat`"):
        semloc.create("features", "xfeat")
