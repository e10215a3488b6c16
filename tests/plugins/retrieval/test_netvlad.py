"""NetVLAD: hloc's state-dict layout, the MATLAB struct layout (a small synthetic .mat built here with the
official field names, shapes and transposes), and the aggregation layer against the official parity data."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.io import savemat

import semloc
from semloc.core.errors import MissingWeightsError
from semloc.core.types import Image
from semloc.plugins.retrieval.netvlad import NetVLADLayer, NetVLADNet, load_mat

SMALL = (4, 4, "M", 6, 6, "M", 8, 8, 8, "M", 8, 8, 8, "M", 8, 8, 8)  # VGG16 'D' pattern, narrow


def test_state_dict_matches_hloc_manifest(shared):
    want = [(k, tuple(s)) for k, s, _ in json.loads((shared / "reference" / "netvlad_hloc.keys.json").read_text())]
    with torch.device("meta"):  # the whitening alone is 512 MB
        net = NetVLADNet()
    assert [(k, tuple(v.shape)) for k, v in net.state_dict().items()] == want


def write_small_mat(path, rng, K=4, white_out=6):
    layers, convs, c_in = [], {}, 3
    names = iter(f"l{i}" for i in range(40))
    for w in SMALL:
        if w == "M":
            layers.append({"name": next(names), "type": "pool"})
            continue
        W = rng.normal(size=(3, 3, c_in, w)).astype(np.float32)
        b = rng.normal(size=(w,)).astype(np.float32)
        weights = np.empty(2, dtype=object)
        weights[0], weights[1] = W, b
        convs[len(layers)] = (W, b)
        layers.append({"name": next(names), "type": "conv", "weights": weights})
        layers.append({"name": next(names), "type": "relu"})
        c_in = w
    layers = layers[:-1]  # conv5_3 has no ReLU: layer 28 is the last conv
    assert len(layers) == 29
    D = c_in
    vlad = np.empty(2, dtype=object)
    vlad[0] = rng.normal(size=(D, K)).astype(np.float32)          # assignment weights, D x K
    vlad[1] = -rng.normal(size=(D, K)).astype(np.float32)         # centres, stored negated
    wpca = np.empty(2, dtype=object)
    wpca[0] = (rng.normal(size=(1, 1, D * K, white_out)) / np.sqrt(D * K)).astype(np.float32)
    wpca[1] = rng.normal(size=(white_out,)).astype(np.float32)
    layers += [{"name": "preL2", "type": "normalize"}, {"name": "vlad_core", "type": "custom", "weights": vlad},
               {"name": "intranorm", "type": "normalize"}, {"name": "postL2", "type": "custom"},
               {"name": "WPCA", "type": "conv", "weights": wpca}, {"name": "finalL2", "type": "custom"}]
    cell = np.empty(len(layers), dtype=object)
    for i, l in enumerate(layers):
        cell[i] = l
    mean = np.tile(np.array([120.0, 115.0, 100.0]), (2, 2, 1))      # averageImage keeps spatial dims
    savemat(path, {"net": {"layers": cell, "meta": {"normalization": {"averageImage": mean}}}})
    return convs, vlad, wpca


def test_matlab_struct_loads_with_hloc_transforms(tmp_path):
    rng = np.random.default_rng(0)
    convs, vlad, wpca = write_small_mat(tmp_path / "Small_struct.mat", rng)
    net = load_mat(tmp_path / "Small_struct.mat")
    modules = list(net.backbone.children())
    for i, (W, b) in convs.items():
        assert np.array_equal(modules[i].weight.detach().numpy(), W.transpose(3, 2, 0, 1))
        assert np.array_equal(modules[i].bias.detach().numpy(), b)
    assert isinstance(modules[28], torch.nn.Conv2d) and len(modules) == 29  # no ReLU after conv5_3
    assert np.array_equal(net.netvlad.score_proj.weight.detach().numpy()[:, :, 0], vlad[0].T)
    assert np.array_equal(net.netvlad.centers.detach().numpy(), -vlad[1])
    assert np.array_equal(net.whiten.weight.detach().numpy(), wpca[0][0, 0].T)
    assert np.allclose(net.mean.numpy(), [120, 115, 100])
    d = net(torch.rand(1, 3, 64, 48))
    assert d.shape == (1, 6) and torch.isclose(d.norm(), torch.tensor(1.0))
    ext = semloc.create("retrieval", "netvlad", weights=str(tmp_path / "Small_struct.mat"))
    assert not ext.random_weights and ext.describe(Image("a", np.zeros((40, 50, 3), np.uint8))).shape == (6,)


def test_aggregation_layer_parity(shared):
    ref = np.load(shared / "reference" / "netvlad_layer_parity.npz")
    layer = NetVLADLayer(512, 64)
    layer.load_state_dict(torch.load(shared / "reference" / "netvlad_layer_random.pth", weights_only=True))
    assert np.array_equal(ref["mat_vlad_core_weights0"].T, ref["score_proj_weight"][:, :, 0])
    assert np.array_equal(-ref["mat_vlad_core_weights1"], ref["centers"])
    fmap = torch.from_numpy(ref["features_map"])
    x = torch.nn.functional.normalize(fmap.reshape(2, 512, -1), dim=1)
    assert np.allclose(x.numpy(), ref["features_prenorm"], atol=1e-6)
    with torch.no_grad():
        a = layer.assignments(x)
        assert np.allclose(a.numpy(), ref["soft_assign"], atol=1e-6)
        assert np.allclose(layer.residual_sums(x, a).numpy(), ref["vlad_unnormalized"], atol=1e-5)
        assert np.allclose(layer(x).numpy(), ref["global_descriptor"], atol=1e-6)


def test_random_mode_is_flagged_and_missing_file_is_named(tmp_path, caplog):
    ext = semloc.create("retrieval", "netvlad")
    assert ext.random_weights and "RANDOM" in caplog.text
    assert ext.describe(Image("a", np.zeros((48, 64, 3), np.uint8))).shape == (32768,)
    with pytest.raises(MissingWeightsError, match="retrieval.weights=.*Pitts30K_struct.mat"):
        semloc.create("retrieval", "netvlad", weights=str(tmp_path / "none.mat"))


def test_hloc_layout_state_dict_loads(tmp_path):
    torch.manual_seed(1)
    net = NetVLADNet(whiten=None)
    torch.save(net.state_dict(), tmp_path / "netvlad_hloc.pth")
    ext = semloc.create("retrieval", "netvlad", weights=str(tmp_path / "netvlad_hloc.pth"))
    assert not ext.random_weights and ext.net.whiten is None
    for k, v in net.state_dict().items():
        assert torch.equal(ext.net.state_dict()[k], v), k
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    x = torch.from_numpy(img).float().permute(2, 0, 1)[None] / 255.0
    net.mean.copy_(torch.tensor(ext.conf.mean))
    with torch.no_grad():
        assert np.allclose(ext.describe(Image("a", img)), net.eval()(x)[0].numpy(), atol=1e-6)
