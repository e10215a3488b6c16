"""Loading an official checkpoint strictly (plugins/features/checkpoints.py): every parameter present and
nothing unknown except the keys named, errors that name the option, the catalogue's file and its origin; and
the RGB tensor the learned detectors take. Small hand-made networks and files stand in for the official ones."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from semloc.core.errors import MissingWeightsError, SemlocError
from semloc.core.types import Image
from semloc.plugins.features.checkpoints import load_strict, rgb_tensor

KEY = "features.xfeat.weights"          # the option the errors name; "xfeat" is a catalogue entry (core.io.weights)


def _net() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(1, 2, 1), nn.BatchNorm2d(2))


def _known_state() -> dict[str, torch.Tensor]:
    """A state dict of _net() with values chosen by hand."""
    return {"0.weight": torch.tensor([1.0, -2.0]).reshape(2, 1, 1, 1), "0.bias": torch.tensor([0.5, 0.25]),
            "1.weight": torch.tensor([3.0, 4.0]), "1.bias": torch.tensor([-1.0, 1.0]),
            "1.running_mean": torch.tensor([0.1, 0.2]), "1.running_var": torch.tensor([2.0, 8.0]),
            "1.num_batches_tracked": torch.tensor(7)}


def _assert_known(net: nn.Module, skip=()) -> None:
    want = _known_state()
    got = net.state_dict()
    for k in want:
        if k not in skip:
            assert torch.equal(got[k], want[k]), k


def test_a_fitting_file_is_loaded_and_the_net_returned_in_eval_mode(tmp_path):
    path = tmp_path / "mine.pt"
    torch.save(_known_state(), path)
    net = _net()
    assert net.training
    out = load_strict(net, str(path), KEY, "xfeat")
    assert out is net and not net.training
    _assert_known(net)
    x = torch.ones(1, 1, 1, 1)                  # BN(eval) of conv: (w*1 + b - mean) / sqrt(var + eps) * gamma + beta
    want = [(1.0 + 0.5 - 0.1) / (2.0 + 1e-5) ** 0.5 * 3.0 - 1.0, (-2.0 + 0.25 - 0.2) / (8.0 + 1e-5) ** 0.5 * 4.0 + 1.0]
    assert net(x).flatten().tolist() == pytest.approx(want, rel=1e-6)


def test_official_name_is_the_file_in_the_weights_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    torch.save(_known_state(), tmp_path / "xfeat.pt")           # the catalogue's file name for xfeat
    _assert_known(load_strict(_net(), "official:xfeat", KEY, "xfeat"))


def test_unwrap_takes_the_state_dict_out_of_the_authors_container(tmp_path):
    path = tmp_path / "wrapped.pth"
    torch.save({"model": {f"module.{k}": v for k, v in _known_state().items()}, "epoch": 3}, path)
    net = load_strict(_net(), str(path), KEY, "xfeat",
                      unwrap=lambda ck: {k.removeprefix("module."): v for k, v in ck["model"].items()})
    _assert_known(net)


def test_no_weights_configured_says_how_to_get_them():
    with pytest.raises(MissingWeightsError) as e:
        load_strict(_net(), None, KEY, "xfeat")
    msg = str(e.value)
    assert "XFeat needs its weights" in msg and f"set {KEY}=official:xfeat" in msg and "semloc weights get=xfeat" in msg
    assert "xfeat.pt" in msg and "verlab/accelerated_features" in msg and "Apache-2.0" in msg
    with pytest.raises(MissingWeightsError):
        load_strict(_net(), "", KEY, "xfeat")


def test_a_missing_file_names_the_option(tmp_path, monkeypatch):
    with pytest.raises(MissingWeightsError, match=f"{KEY}: weight file .*nothing.pt not found"):
        load_strict(_net(), str(tmp_path / "nothing.pt"), KEY, "xfeat")
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(MissingWeightsError, match="semloc weights get=xfeat"):
        load_strict(_net(), "official:xfeat", KEY, "xfeat")


def test_an_unknown_catalogue_name_is_an_error():
    with pytest.raises(SemlocError, match="no official weight file named 'nope'"):
        load_strict(_net(), "/any.pt", KEY, "nope")


def test_a_file_that_is_not_a_checkpoint_is_named(tmp_path):
    path = tmp_path / "junk.pt"
    path.write_bytes(b"this is not a zip archive or a pickle" * 4)
    with pytest.raises(SemlocError, match=f"{KEY}: .*junk.pt is not a XFeat checkpoint"):
        load_strict(_net(), str(path), KEY, "xfeat")


def test_an_unwrap_that_does_not_fit_the_file_is_named(tmp_path):
    path = tmp_path / "bare.pt"
    torch.save(_known_state(), path)
    with pytest.raises(SemlocError, match="bare.pt is not a XFeat checkpoint \\(KeyError"):
        load_strict(_net(), str(path), KEY, "xfeat", unwrap=lambda ck: ck["state_dict"])


def test_a_torch_file_that_holds_no_state_dict_is_named(tmp_path):
    path = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), path)
    with pytest.raises(SemlocError, match="tensor.pt"):
        load_strict(_net(), str(path), KEY, "xfeat")


def test_a_missing_parameter_is_an_error_unless_ignored(tmp_path):
    path = tmp_path / "short.pt"
    state = _known_state()
    del state["0.bias"]
    torch.save(state, path)
    with pytest.raises(SemlocError, match=r"does not fit XFeat \(missing \['0.bias'\], unexpected \[\]\): is it xfeat.pt\?"):
        load_strict(_net(), str(path), KEY, "xfeat")
    net = load_strict(_net(), str(path), KEY, "xfeat", ignore=["0.bias"])
    _assert_known(net, skip={"0.bias"})
    assert torch.equal(net.state_dict()["0.bias"], _net().state_dict()["0.bias"])     # its own initial value


def test_an_unknown_key_is_an_error_unless_ignored(tmp_path):
    path = tmp_path / "long.pt"
    torch.save({**_known_state(), "head.extra": torch.zeros(1)}, path)
    with pytest.raises(SemlocError, match=r"missing \[\], unexpected \['head.extra'\]"):
        load_strict(_net(), str(path), KEY, "xfeat")
    _assert_known(load_strict(_net(), str(path), KEY, "xfeat", ignore=("head.extra",)))


def test_a_tensor_of_another_shape_is_another_model_of_the_family(tmp_path):
    path = tmp_path / "wide.pt"
    torch.save({**_known_state(), "0.bias": torch.zeros(5)}, path)
    with pytest.raises(SemlocError) as e:
        load_strict(_net(), str(path), KEY, "xfeat")
    msg = str(e.value)
    assert msg.startswith(f"{KEY}: {path} does not fit XFeat (size mismatch for 0.bias") and msg.endswith("is it xfeat.pt?")
    assert "torch.Size([5])" in msg and "torch.Size([2])" in msg


def test_rgb_tensor_is_1_3_h_w_float_in_0_1():
    px = np.array([[[255, 0, 51], [0, 102, 255], [10, 20, 30]],
                   [[1, 2, 3], [204, 153, 0], [255, 255, 255]]], np.uint8)          # H=2, W=3, RGB
    t = rgb_tensor(Image("a.png", px), torch.device("cpu"))
    assert t.shape == (1, 3, 2, 3) and t.dtype == torch.float32 and t.device.type == "cpu"
    want = np.array([[[1.0, 0.0, 10], [1, 0.8, 1.0]],                       # red, in /255 where not exact
                     [[0.0, 0.4, 20], [2, 0.6, 1.0]],                       # green
                     [[0.2, 1.0, 30], [3, 0.0, 1.0]]])                      # blue
    want[:, 0, 2] /= 255
    want[:, 1, 0] /= 255
    np.testing.assert_allclose(t[0].numpy(), want, rtol=1e-6)
    assert px[0, 0].tolist() == [255, 0, 51]                                                # the image is left alone
