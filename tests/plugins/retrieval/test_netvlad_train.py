"""`semloc train-retrieval`: positives and negatives from poses, the paper's triplet loss and whitening
checked by hand, the segmenter's encoder as initialization, deterministic resume, and the exported file
read by the NetVLAD plugin."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import SemlocError
from semloc.plugins.retrieval import netvlad_train as T
from semloc.plugins.retrieval.netvlad import MobileNetVLADNet, load_semloc

SMALL = dict(resize_max=128, clusters=8, negatives=3, batch_size=2, freeze_until=14, kmeans_images=8, whiten_dim=8,
             epochs=2)


def _conf(data, val, out, **kw):
    return T.TrainConf(data=[str(data)], val=[str(val)], out=str(out), **{**SMALL, **kw})


@pytest.fixture(scope="module")
def held_out_copy(tiny_world, tmp_path_factory):
    """A second folder of the tiny world, so the held-out check runs (its recall is not the point here)."""
    dst = tmp_path_factory.mktemp("val") / "tiny"
    shutil.copytree(tiny_world, dst)
    return dst


def _world(q_centers, q_axes, db_centers, db_axes) -> T.World:
    return T.World("w", [f"db{i}" for i in range(len(db_centers))], [], np.array(db_centers, float),
                   np.array(db_axes, float), ["q"], [], ["night"], np.array(q_centers, float), np.array(q_axes, float))


def test_positives_and_negatives_follow_distance_and_viewing_angle():
    z, back = [0, 0, 1], [0, 0, -1]
    c60 = [np.sin(np.radians(60)), 0, np.cos(np.radians(60))]
    c100 = [np.sin(np.radians(100)), 0, np.cos(np.radians(100))]
    w = _world([[0, 0, 0]], [z],
               [[5, 0, 0], [5, 0, 0], [30, 0, 0], [15, 0, 0], [5, 0, 0], [0, 9.9, 0], [5, 0, 0]],
               [z, back, z, z, c60, z, c100])
    pos, neg = w.relations(T.TrainConf(data=["x"]))
    #      near+same  near+opposite  far  15 m (neither)  60 deg (neither)  9.9 m  100 deg
    assert pos[0].tolist() == [True, False, False, False, False, True, False]
    assert neg[0].tolist() == [False, True, True, False, False, False, True]


def test_triplet_loss_is_the_papers_ranking_loss():
    q, p = torch.tensor([1.0, 0.0]), torch.tensor([0.8, 0.6])          # |q - p|^2 = 0.04 + 0.36 = 0.4
    n1, n2 = torch.tensor([0.6, 0.8]), torch.tensor([-1.0, 0.0])        # |q - n1|^2 = 0.8, |q - n2|^2 = 4
    d = torch.stack([q, p, n1, n2])
    # margin 0.5: max(0, 0.4 + 0.5 - 0.8) + max(0, 0.4 + 0.5 - 4) = 0.1
    assert T.triplet_loss(d, 2, 0.5).item() == pytest.approx(0.1, abs=1e-6)
    assert T.triplet_loss(d, 2, 0.1).item() == pytest.approx(0.0, abs=1e-7)


def test_pca_whitening_gives_zero_mean_and_identity_covariance():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((500, 40)) @ rng.standard_normal((40, 40)) * 3 + 7
    w, b = T.pca_whitening(x, 10)
    y = x @ w.T + b
    assert w.shape == (10, 40)
    np.testing.assert_allclose(y.mean(0), 0, atol=1e-4)
    np.testing.assert_allclose(np.cov(y.T), np.eye(10), atol=1e-3)
    # the kept directions are the leading principal ones: the variance they explain is the top 10 eigenvalues'
    lam = np.sort(np.linalg.eigvalsh(np.cov(x.T)))[::-1]
    np.testing.assert_allclose(np.sort(1 / np.sum(w ** 2, axis=1))[::-1], lam[:10], rtol=1e-3)


def test_backbone_starts_from_the_shipped_segmenters_encoder(tiny_world, tmp_path):
    from semloc.plugins.segmentation import deeplab as D

    world = T.load_world(str(tiny_world), 128)
    net = T.build(T.TrainConf(data=["x"], clusters=8, kmeans_images=4), [world], torch.device("cpu"))
    seg = D.load_model(D.shipped_model_path("synth_night"))[0].backbone.state_dict()
    got = net.backbone.state_dict()
    assert got.keys() == seg.keys() and all(torch.equal(got[k], seg[k]) for k in seg)
    c = net.netvlad.centers.detach()
    np.testing.assert_allclose(c.norm(dim=0).numpy(), 1, atol=1e-5)   # unit centres from k-means


@pytest.mark.slow
def test_resume_after_interruption_equals_an_uninterrupted_run(tiny_world, held_out_copy, tmp_path):
    torch.set_num_threads(1)
    whole = T.train(_conf(tiny_world, held_out_copy, tmp_path / "whole"))

    def interrupt(epoch, stats):
        if epoch == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        T.train(_conf(tiny_world, held_out_copy, tmp_path / "cut"), on_epoch_end=interrupt)
    assert torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["epoch"] == 0
    resumed = T.train(_conf(tiny_world, held_out_copy, tmp_path / "cut"))
    a, b = whole["model"].state_dict(), resumed["model"].state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert whole["history"] == resumed["history"] and len(resumed["history"]) == 3   # epoch 0 = initialization
    report = json.loads((tmp_path / "cut" / "report.json").read_text())["held_out"]
    assert {"all", "day", "night"} <= set(report["whitened"]) and report["whitened"]["all"]["queries"] == 12
    with pytest.raises(SemlocError, match="another training config"):
        T.train(_conf(tiny_world, held_out_copy, tmp_path / "cut", lr=1e-2))
    with pytest.raises(SemlocError, match="also training worlds"):
        T.train(_conf(tiny_world, tiny_world, tmp_path / "same"))


def test_exported_model_is_read_by_the_netvlad_plugin(tiny_world, held_out_copy, tmp_path):
    from semloc.core.io.dataset import Dataset

    T.train(_conf(tiny_world, held_out_copy, tmp_path, epochs=1))
    ck = torch.load(tmp_path / "model.pt", weights_only=True)
    assert ck["model_state"]["netvlad.centers"].dtype == torch.float16 and ck["arch"]["whiten"] == [160 * 8, 8]
    r = semloc.create("retrieval", "netvlad", weights=str(tmp_path / "model.pt"), resize_max=128)
    assert not r.random_weights and isinstance(r.net, MobileNetVLADNet)
    ds = Dataset.open(tiny_world)
    d = r.describe(ds.image(ds.database[0].name))
    assert d.shape == (8,) and np.linalg.norm(d) == pytest.approx(1, abs=1e-5)
    # the plugin's descriptor is the trained network's on the same preprocessing (float16 storage aside)
    net = load_semloc(tmp_path / "model.pt")
    x = torch.from_numpy(T.prepare(ds.image(ds.database[0].name).pixels, 128)).permute(2, 0, 1)[None].float() / 255
    np.testing.assert_allclose(d, net(x)[0].detach().numpy(), atol=1e-6)
    unwhite = semloc.create("retrieval", "netvlad", weights=str(tmp_path / "model.pt"), resize_max=128, whiten=False)
    assert unwhite.describe(ds.image(ds.database[0].name)).shape == (160 * 8,)


def test_train_retrieval_command(tiny_world, held_out_copy, tmp_path, capsys):
    from semloc.cli import main

    opts = [f"{k}={v}" for k, v in {**SMALL, "epochs": 1}.items()]
    rc = main(["train-retrieval", f"data=[{tiny_world}]", f"val=[{held_out_copy}]", f"out={tmp_path}", *opts])
    assert rc == 0 and (tmp_path / "model.pt").exists() and (tmp_path / "last.pt").exists()
    assert "held-out retrieval recall" in capsys.readouterr().out
    assert main(["train-retrieval", f"data=[{tiny_world}]", f"out={tmp_path / 'x'}", "negatives=0"]) == 2


def test_not_a_semloc_model_is_named(tmp_path):
    torch.save({"backbone.0.weight": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a semloc NetVLAD model"):
        load_semloc(tmp_path / "other.pt")
