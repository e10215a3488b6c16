"""R2D2 against ../shared/reference: manifests, the official checkpoint layouts, and parity with the
official code (random weights and the real r2d2_WASF_N16.pt)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import ConfigError, MissingWeightsError
from semloc.core.types import Image
from semloc.plugins.features.r2d2 import R2D2Net, extract_multiscale, load_r2d2, normalize_rgb

OFFICIAL = ["r2d2_WASF_N16", "r2d2_WAF_N16", "r2d2_WASF_N8_big", "faster2d2_WASF_N16"]


def manifest(shared, name):
    return [(k.removeprefix("module."), tuple(s)) for k, s, _ in json.loads((shared / "reference" / f"{name}.keys.json").read_text())]


@pytest.mark.parametrize("name,kw", [("r2d2_WASF_N16", {}), ("r2d2_WAF_N16", {}), ("r2d2_WASF_N8_big", {"mchan": 6}),
                                     ("faster2d2_WASF_N16", {"fast": True})])
def test_state_dict_equals_manifest(shared, name, kw):
    ours = [(k, tuple(v.shape)) for k, v in R2D2Net(**kw).state_dict().items()]
    assert ours == manifest(shared, name)


@pytest.mark.parametrize("name", OFFICIAL)
def test_official_files_load(shared, name):
    net = load_r2d2(shared / "reference" / "official_weights" / "naver_r2d2" / f"{name}.pt")
    assert all(p.device.type == "cpu" for p in net.state_dict().values())
    out = net(torch.zeros(1, 3, 32, 48))
    assert out["descriptors"].shape == (1, 128, 32, 48) and out["reliability"].shape == (1, 1, 32, 48)


def test_random_checkpoint_and_unknown_net_string(shared, tmp_path):
    load_r2d2(shared / "reference" / "r2d2_random.pt")
    ckpt = torch.load(shared / "reference" / "r2d2_random.pt", weights_only=True)
    ckpt["net"] = "__import__('os').system('echo pwned')"
    torch.save(ckpt, tmp_path / "evil.pt")
    with pytest.raises(ValueError, match="unknown R2D2 network .* never evaluates"):
        load_r2d2(tmp_path / "evil.pt")


@pytest.mark.parametrize("weights,parity", [("r2d2_random.pt", "r2d2_parity.npz"),
                                            ("official_weights/naver_r2d2/r2d2_WASF_N16.pt", "r2d2_WASF_N16_official_parity.npz")])
@pytest.mark.slow
def test_parity_with_official_code(shared, weights, parity):
    ref = np.load(shared / "reference" / parity)
    net = load_r2d2(shared / "reference" / weights)
    assert np.allclose(normalize_rgb(ref["image_rgb_uint8"]).numpy(), ref["image"], atol=1e-6)
    with torch.no_grad():
        raw = net(torch.from_numpy(ref["crop_image"]))
    # float32 convolutions sum in a CPU-dependent order: measured max |diff| 1.6e-5 (reliability) on an
    # AVX2-only AMD EPYC, under 1e-5 on the earlier machines; outputs are in [0, 1] after 17 conv layers
    for key in ("descriptors", "reliability", "repeatability"):
        assert np.allclose(raw[key].numpy(), ref[f"raw_{key}"], atol=5e-5), key
    for cfg in ("A", "B"):
        p = {k[len(cfg) + 7:]: float(ref[k]) for k in ref.files if k.startswith(f"{cfg}_param_")}
        assert np.isclose(p["scale_f"], 2**0.25)
        p["scale_f"] = 2**0.25  # the npz holds a float32 copy; the official run used the exact value
        for fmt in (torch.contiguous_format, torch.channels_last):   # the plugin runs channels-last (faster)
            xys, desc, scores = extract_multiscale(net.to(memory_format=fmt),
                                                   torch.from_numpy(ref["image"]).contiguous(memory_format=fmt),
                                                   p["scale_f"], p["min_scale"], p["max_scale"], int(p["min_size"]),
                                                   int(p["max_size"]), p["reliability_thr"], p["repeatability_thr"])
            assert np.array_equal(xys.numpy(), ref[f"{cfg}_all_xys"]), (cfg, fmt)  # keypoints exactly
            assert np.allclose(scores.numpy(), ref[f"{cfg}_all_scores"], rtol=1e-5, atol=1e-6)
            assert np.allclose(desc.numpy(), ref[f"{cfg}_all_descriptors"], atol=1e-5)
        # the plugin: top-k by score, COLMAP convention (+0.5), strongest first
        ext = semloc.create("features", "r2d2", weights=str(shared / "reference" / weights), top_k=int(p["top_k"]),
                            min_size=int(p["min_size"]), max_size=int(p["max_size"]))
        f = ext.extract(Image("p.png", ref["image_rgb_uint8"]))
        want, want_desc = ref[f"{cfg}_keypoints"][::-1], ref[f"{cfg}_descriptors"][::-1]
        assert len(f) == len(want)
        # compared in (x, y) order: keypoints whose scores tie to float32 rounding may swap places between CPUs
        ours, theirs = np.lexsort(f.keypoints.T[::-1]), np.lexsort(want[:, 1::-1].T)
        assert np.allclose(f.keypoints[ours] - 0.5, want[theirs, :2], rtol=0, atol=1e-4)  # +0.5 in float32
        assert np.allclose(f.descriptors[ours], want_desc[theirs], atol=1e-5)


def test_missing_weights_name_the_key_and_the_file(tmp_path):
    with pytest.raises(MissingWeightsError, match=r"features.r2d2.weights=.*r2d2_WASF_N16.pt.*github.com/naver/r2d2"):
        semloc.create("features", "r2d2")
    with pytest.raises(MissingWeightsError, match="not found"):
        semloc.create("features", "r2d2", weights=str(tmp_path / "none.pt"))
    with pytest.raises(ConfigError):
        semloc.create("features", "r2d2", scale_f=0.5)
