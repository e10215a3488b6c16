"""The segmenters shipped in semloc/models, on synthetic images they were not trained on.

They were trained on the `segtrain` worlds with seeds 1 and 2 (README, "Shipped models"); these images come
from the demo's world (default preset, seed 0): other buildings, textures, trees, cars and people.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from semloc.core import labels as L
from semloc.core.synth.world import render_session
from semloc.plugins.segmentation import deeplab as D


@pytest.fixture(scope="module")
def held_out():
    return {"day": render_session("default", 0, "db", 5) + render_session("default", 0, "day", 5),
            "night": render_session("default", 0, "night", 8),
            "night_v1": render_session("default", 0, "night", 8, night="night_v1")}


def _miou(model, images) -> float:
    conf = 0
    with torch.no_grad():
        for _, rgb, gt in images:
            conf = conf + L.confusion(model(D.normalize(rgb)).argmax(1)[0].numpy(), gt)
    return L.mean_iou(conf)


def test_shipped_files_are_small_and_carry_their_architecture():
    assert {"synth_day", "synth_night"} <= set(D.shipped_models())
    total = sum(D.shipped_model_path(n).stat().st_size for n in ("synth_day", "synth_night"))
    assert total <= 10 * 2**20
    ckpt = D.load_checkpoint(D.shipped_model_path("synth_night"))
    assert ckpt["arch"]["backbone"] == "mobilenetv2" and ckpt["label_set"] == "train_id"


@pytest.mark.slow
def test_day_miou_and_the_night_fine_tuning_gain(held_out):
    day_model = D.load_model(D.shipped_model_path("synth_day"))[0]
    night_model = D.load_model(D.shipped_model_path("synth_night"))[0]
    day, day_before = _miou(night_model, held_out["day"]), _miou(day_model, held_out["day"])
    before, after = _miou(day_model, held_out["night_v1"]), _miou(night_model, held_out["night_v1"])
    calibrated = _miou(day_model, held_out["night"]), _miou(night_model, held_out["night"])
    print(f"\nheld-out mIoU: day {day_before:.3f} (day model), {day:.3f} (after the night fine-tuning); "
          f"night_v1 {before:.3f} before the 30-image night fine-tuning, {after:.3f} after; calibrated night "
          f"{calibrated[0]:.3f} before, {calibrated[1]:.3f} after")
    # measured on the models retrained on the supersampled renders: day 0.703 (day model), 0.696 (night
    # model); night_v1 (the night they were trained on) 0.198 -> 0.423 (the earlier, point-sampled models:
    # 0.705, 0.691; 0.201 -> 0.398); the calibrated night (FORMAT_VERSION 3) 0.292 -> 0.404
    assert day_before >= 0.7 and day >= 0.65
    assert after >= before + 0.15
    assert calibrated[1] >= calibrated[0] + 0.05     # the fine-tuning still helps on the night it never saw
    assert calibrated[1] >= 0.39      # README: 0.404 against 0.423 on night_v1 (not retrained); 3 points lost fail


def test_demo_segments_queries_with_the_shipped_model():
    import semloc

    cfg = semloc.compose("demo")
    assert cfg.segmentation.name == "deeplabv3plus" and cfg.segmentation.weights == "semloc:synth_night"
    seg = semloc.api.components(cfg).segmentation
    rgb = np.zeros((48, 64, 3), np.uint8)
    from semloc.core.types import Camera, Image

    out = seg.segment(Image("q.jpg", rgb, Camera("SIMPLE_PINHOLE", 64, 48, [50, 32, 24])))
    assert out.labels.shape == (48, 64) and not out.oracle


@pytest.mark.slow
def test_the_plugin_channels_last_gives_the_models_labels(held_out):
    """The plugin runs its convolutions channels-last (faster on CPU): on the held-out night images its
    labels are the plain (contiguous) model's argmax, pixel for pixel."""
    import semloc
    from semloc.core.types import Image

    seg = semloc.create("segmentation", "deeplabv3plus", weights="semloc:synth_night")
    model = D.load_model(D.shipped_model_path("synth_night"))[0].eval()
    for name, rgb, _ in held_out["night"]:
        with torch.no_grad():
            want = L.remap(model(D.normalize(rgb)).argmax(1)[0].to(torch.uint8).numpy(), seg.label_set)
        assert np.array_equal(seg.segment(Image(name, rgb)).labels, want), name
