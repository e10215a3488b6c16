"""`semloc train-features model=d2net`: the loss and the correspondences checked by hand, deterministic
resume, the exported file read by the official loader, and the CLI route."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import SemlocError
from semloc.core.types import Camera, Pose
from semloc.plugins.features import d2net_train as D
from semloc.plugins.features import superpoint_train as SP

SMALL = dict(crop=[64, 96], pairs_per_epoch=2, batch_size=1, epochs=2, eval_pairs=2, eval_keypoints=200)


def _maps():
    fa = torch.zeros(2, 2, 6)
    fa[0] = 1.0                                  # every A position (1, 0)
    fa[:, 1, 4] = torch.tensor([1.0, 1.0])       # except (1, 4): (1, 1) / sqrt 2
    fb = torch.zeros(2, 2, 6)
    fb[1] = 1.0                                  # every B position (0, 1)
    fb[:, 0, 0] = torch.tensor([0.6, 0.8])
    fb[:, 0, 3] = torch.tensor([0.8, 0.6])
    return fa, fb


def test_loss_by_hand_with_the_hardest_negative_on_either_side():
    conf = D.TrainConf(data=["x"], margin=1.0, safe_radius=1)
    fa, fb = _maps()
    pa, pb = torch.tensor([[0.0], [0.0]]), torch.tensor([[0.0], [0.0]])   # A (0, 0) is B (0, 0)
    # p = |(1,0) - (0.6,0.8)|^2 = 2 - 2 * 0.6 = 0.8. Negatives beyond 1 feature pixel (columns >= 2):
    # for d_A in B: (0,1) -> 2, (0.8,0.6) -> 2 - 1.6 = 0.4; for d_B in A: (1,0) -> 0.8,
    # (1,1)/sqrt2 -> 2 - 2 * 1.4 / sqrt2 = 0.0201. One correspondence: its score weight is 1.
    want = 1.0 + 0.8 - (2 - 2 * 1.4 / np.sqrt(2))
    assert D.d2_loss(fa, fb, pa, pb, conf).item() == pytest.approx(want, abs=1e-5)
    fa[:, 1, 4] = torch.tensor([1.0, 0.0])      # now the hardest negative is B's (0.8, 0.6): 0.4
    assert D.d2_loss(fa, fb, pa, pb, conf).item() == pytest.approx(1.0 + 0.8 - 0.4, abs=1e-5)
    # the position itself and its neighbour within the safe radius are never negatives
    fb[:, 0, 1] = torch.tensor([1.0, 0.0])
    assert D.d2_loss(fa, fb, pa, pb, conf).item() == pytest.approx(1.0 + 0.8 - 0.4, abs=1e-5)
    # outside B's map (no bilinear neighbours): no term
    assert D.d2_loss(fa, fb, pa, torch.tensor([[5.0], [0.0]]), conf) is None


def test_sample_positions_of_a_fronto_parallel_plane_are_the_hand_computed_shift():
    cam = Camera("PINHOLE", 96, 64, np.array([100.0, 100.0, 48.0, 32.0]))
    depth = np.full((64, 96), 10.0, np.float32)
    rgb = np.zeros((64, 96, 3), np.uint8)
    a = SP.View("a", "db", rgb, depth, cam, Pose.identity())
    b = SP.View("b", "db", rgb, depth, cam, Pose(np.array([1.0, 0, 0, 0]), np.array([-1.0, 0, 0])))  # centre x = +1 m
    conf = D.TrainConf(data=["x"], crop=[64, 96])
    _, _, pos_a, pos_b = D.make_sample([a, b], SP.Pair(0, 1, "db"), conf, np.random.default_rng(0))
    # feature (i, j) is pixel 4 i + 1.5; read at pixel 4 j + 2 (COLMAP 4 j + 2.5), B sees it 10 px left:
    # B's feature column ((4 j + 2.5 - 10) - 0.5 - 1.5) / 4 = j - 2.375, row (4 i + 2.5 - 0.5 - 1.5) / 4 = i + 0.125
    # (the 10 px shift is 2.5 feature pixels, the read pixel 1/8 of one off the feature's centre);
    # columns with 4 j + 2 < 10 fall outside B; the map is (64/4 - 1) x (96/4 - 1) (a 2x2 pooling of stride 1)
    assert pos_a[1].min() == 2 and len(pos_a[0]) == 15 * (23 - 2)
    np.testing.assert_allclose(pos_b[1], pos_a[1] - 2.375, atol=1e-4)
    np.testing.assert_allclose(pos_b[0], pos_a[0] + 0.125, atol=1e-4)


@pytest.mark.slow
def test_resume_equals_an_uninterrupted_run_and_the_file_loads_officially(tiny_world, tmp_path):
    torch.set_num_threads(1)
    def conf(out, **kw):
        return D.TrainConf(data=[str(tiny_world)], out=str(out), **{**SMALL, **kw})
    whole = D.train(conf(tmp_path / "whole"))

    def interrupt(epoch, stats):
        if epoch == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        D.train(conf(tmp_path / "cut"), on_epoch_end=interrupt)
    resumed = D.train(conf(tmp_path / "cut"))
    a, b = whole["model"].state_dict(), resumed["model"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a) and whole["history"] == resumed["history"]
    assert np.isfinite(whole["history"][0]["loss"])
    init = D.D2NetModel()
    D.vgg_init(init)
    assert not torch.equal(a["dense_feature_extraction.model.0.weight"], init.state_dict()["dense_feature_extraction.model.0.weight"])
    with pytest.raises(SemlocError, match="another training config"):
        D.train(conf(tmp_path / "cut", lr=1e-2))
    # the official layout ({"model": state dict}, strict keys) read through the plugin path
    d2 = semloc.create("features", "d2net", weights=str(tmp_path / "cut" / "model.pt"))
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(tiny_world)
    f = d2.extract(ds.image(ds.database[0].name))
    assert f.descriptors.shape[1] == 512


def test_held_out_report_of_an_image_against_itself_is_perfect(tiny_world):
    """The report's extractor and scoring on a pair whose warp is the identity: every keypoint repeats and
    each keypoint's mutual match is itself, whatever the weights (a random-weight net here); only the
    keypoints without depth (sky) count as matches that are not right."""
    torch.manual_seed(0)
    net = D.D2NetModel()
    D.vgg_init(net)
    net.eval()
    conf = D.TrainConf(data=["x"], eval_pairs=1, eval_keypoints=300)
    views, _ = SP.load_world(str(tiny_world), conf)
    extract = D.extractor(net, conf, torch.device("cpu"))
    kp, _ = extract(views[0])
    col, row = np.floor(kp).astype(int).T
    visible = views[0].depth[row, col] > 0
    rep = SP.evaluate_matching(extract, [(views, [SP.Pair(0, 0, "db")])], conf)["db"]
    assert len(kp) > 100 and rep["repeatability"] == 1.0
    assert rep["correct_matches"] == visible.sum() and rep["precision"] == pytest.approx(visible.mean(), abs=1e-4)


def test_cli_routes_model_options_and_refuses_an_unknown_model(tmp_path, capsys):
    from semloc.cli import main

    assert main(["train-features", "model=sift", "data=[x]", f"out={tmp_path}"]) != 0
    assert "choose one of ['d2net', 'superpoint']" in capsys.readouterr().err
    # an option of the other model is refused, naming the valid ones
    assert main(["train-features", "model=d2net", "data=[x]", f"out={tmp_path}", "+d2net.corners=5"]) != 0
    err = capsys.readouterr().err
    assert "unknown option 'corners'" in err and "safe_radius" in err
