"""DeepLabv3+: the VainF Cityscapes checkpoint layout, safe loading, inference output."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from semloc.core.errors import MissingWeightsError, SemlocError
from semloc.core.types import Camera, Image
from semloc.plugins.segmentation import deeplab as D

MANIFESTS = {"mobilenetv2": "deeplabv3plus_mobilenet_cityscapes.keys.json",
             "resnet101": "deeplabv3plus_resnet101_cityscapes.keys.json"}


@pytest.mark.parametrize("backbone", sorted(MANIFESTS))
def test_state_dict_equals_the_official_manifest(shared, backbone):
    ref = json.loads((shared / "reference" / MANIFESTS[backbone]).read_text())
    mine = [[k, list(v.shape), str(v.dtype).removeprefix("torch.")] for k, v in D.DeepLabV3Plus(D.Arch(backbone)).state_dict().items()]
    assert mine == ref  # names, order, shapes and dtypes


def _published_checkpoint(path, backbone="mobilenetv2", seed=0):
    """A checkpoint as VainF's main.py save_ckpt writes it (random weights)."""
    torch.manual_seed(seed)
    model = D.DeepLabV3Plus(D.Arch(backbone))
    for m in model.modules():  # non-trivial BatchNorm statistics, so that loading them is observable
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)
    sched = torch.optim.lr_scheduler.StepLR(opt, 10)
    torch.save({"cur_itrs": 30000, "model_state": model.state_dict(), "optimizer_state": opt.state_dict(),
                "scheduler_state": sched.state_dict(), "best_score": np.float64(0.7213)}, path)
    return model.eval()


def test_published_layout_loads_safely_and_gives_the_models_output(tmp_path):
    path = tmp_path / "best_deeplabv3plus_mobilenet_cityscapes_os16.pth"
    ref = _published_checkpoint(path)
    with pytest.raises(Exception, match="scalar"):   # why the allowlist exists
        torch.load(path, weights_only=True)
    model, ckpt = D.load_model(path, D.Arch("mobilenetv2"))
    assert isinstance(ckpt["best_score"], np.floating) and ckpt["cur_itrs"] == 30000
    x = torch.randn(1, 3, 97, 131)
    with torch.no_grad():
        assert torch.equal(model(x), ref(x))


def test_loader_refuses_arbitrary_pickled_code(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    path = tmp_path / "evil.pth"
    torch.save({"model_state": {}, "x": Evil()}, path)
    with pytest.raises(SemlocError, match="not a loadable"):
        D.load_checkpoint(path)


def test_wrong_backbone_is_named(tmp_path):
    path = tmp_path / "mobilenet.pth"
    _published_checkpoint(path)
    with pytest.raises(SemlocError, match="backbone"):
        D.load_model(path, D.Arch("resnet101"))


def test_missing_weights_say_what_to_set(monkeypatch, tmp_path):
    monkeypatch.delenv("SEMLOC_DEEPLAB_WEIGHTS", raising=False)
    with pytest.raises(MissingWeightsError, match="segmentation.weights"):
        D.resolve_weights(None)
    with pytest.raises(MissingWeightsError, match="shipped"):
        D.resolve_weights("semloc:no_such_model")
    with pytest.raises(MissingWeightsError, match="does not exist"):
        D.load_checkpoint(tmp_path / "absent.pth")


@pytest.mark.parametrize("os_, stride", [(16, 16), (8, 8)])
def test_output_stride_sets_the_feature_resolution(os_, stride):
    net = D.DeepLabV3Plus(D.Arch("mobilenetv2", output_stride=os_)).eval()
    with torch.no_grad():
        feats = net.backbone(torch.zeros(1, 3, 256, 320))
    # stem: 3x3 stride 2 without padding (VainF): 256x320 -> 127x159; stride-2 blocks then halve (ceil)
    assert feats["low_level"].shape[-2:] == (64, 80)
    assert feats["out"].shape[1] == 320
    assert feats["out"].shape[-2:] == (64 * 4 // stride, 80 * 4 // stride)


def test_segmenter_plugin_outputs_train_ids_at_image_size(tmp_path):
    import semloc

    path = tmp_path / "vainf.pth"
    _published_checkpoint(path)
    seg = semloc.create("segmentation", "deeplabv3plus", weights=str(path))
    rgb = np.random.default_rng(0).integers(0, 255, (75, 101, 3), dtype=np.uint8)
    lab = seg.segment(Image("q.jpg", rgb, Camera("SIMPLE_PINHOLE", 101, 75, [80, 50, 37])))
    assert lab.labels.shape == (75, 101) and lab.labels.dtype == np.uint8 and lab.labels.max() < 19
    assert not lab.oracle and "deeplabv3plus" in lab.source
    with torch.no_grad():
        direct = seg.model(D.normalize(rgb)).argmax(1)[0].numpy()
    assert np.array_equal(lab.labels, direct)


def test_sliding_window_covers_the_image_and_matches_full_inference_for_one_window():
    net = D.DeepLabV3Plus(D.Arch("mobilenetv2", width_mult=0.5, aspp_channels=16, low_project=8)).eval()
    x = torch.randn(1, 3, 96, 160)
    assert torch.equal(D.predict_logits(net, x, window=None), D.predict_logits(net, x, window=200))
    tiled = D.predict_logits(net, x, window=64, overlap=0.5)
    assert tiled.shape == (1, 19, 96, 160) and torch.isfinite(tiled).all()
    assert D._windows(160, 64, 32) == [0, 32, 64, 96]


def test_unknown_label_set_is_a_config_error(tmp_path):
    import semloc
    from semloc.core.errors import ConfigError

    with pytest.raises(ConfigError, match="label_set"):
        semloc.create("segmentation", "deeplabv3plus", weights=str(tmp_path / "x.pth"), label_set="coco")
