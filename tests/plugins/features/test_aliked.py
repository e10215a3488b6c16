"""ALIKED with the authors' checkpoints (../shared/reference/official_weights/shiaoming_aliked)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import MissingWeightsError, SemlocError

from .conftest import correct_under_homography

DIR = "reference/official_weights/shiaoming_aliked"


@pytest.mark.slow
@pytest.mark.parametrize("model", ["aliked-n16", "aliked-n32"])
def test_correct_matches_on_graf_at_least_kornias_reference_call(shared, graf13, model):
    """The plugin against kornia's ALIKED loaded as `ALIKED.from_pretrained` loads it, same settings, both matched
    by kornia's mutual NN: correct matches (3 px under the true homography) at least as many."""
    import kornia.feature as KF

    im1, im3, H = graf13
    path = shared / DIR / f"{model}.pth"
    ref = KF.ALIKED(model_name=model, max_num_keypoints=4096, detection_threshold=0.2, nms_radius=2)
    ref.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    tensors = [torch.from_numpy(im.pixels.transpose(2, 0, 1).astype(np.float32) / 255.0)[None] for im in (im1, im3)]
    with torch.no_grad():
        r = [ref.eval()(t)[0] for t in tensors]
    _, idx = KF.match_mnn(r[0].descriptors, r[1].descriptors)
    want = correct_under_homography(r[0].keypoints[idx[:, 0]].numpy(), r[1].keypoints[idx[:, 1]].numpy(), H)

    aliked = semloc.create("features", "aliked", weights=str(path), model=model)
    f1, f3 = aliked.extract(im1), aliked.extract(im3)
    m = semloc.create("matcher", "nearest_neighbor").match(f1, f3)
    got = correct_under_homography(f1.keypoints[m.indices[:, 0]] - 0.5, f3.keypoints[m.indices[:, 1]] - 0.5, H)
    assert got >= want > 200, (got, want)      # n16: 443 and 443 measured (of 765 mutual NN)
    # keypoints: kornia's (pixel centres at integers) + 0.5, COLMAP's convention
    assert np.allclose(np.sort(f1.keypoints[:, 0]), np.sort(r[0].keypoints[:, 0].numpy() + 0.5), atol=1e-4)
    assert f1.dim == 128 and f1.image_size == (800, 640) and np.all(np.diff(f1.scores) <= 0)
    assert np.allclose(np.linalg.norm(f1.descriptors, axis=1), 1, atol=1e-5)


def test_weights_errors(shared, tmp_path, monkeypatch):
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(MissingWeightsError, match=r"official:aliked_n16 after `semloc weights get=aliked_n16`"):
        semloc.create("features", "aliked")
    with pytest.raises(SemlocError, match=r"does not fit ALIKED n32"):    # the n16 file is not the n32 network
        semloc.create("features", "aliked", weights=str(shared / DIR / "aliked-n16.pth"), model="aliked-n32")
    with pytest.raises(Exception, match="model must be one of"):
        semloc.create("features", "aliked", model="aliked-n99")
