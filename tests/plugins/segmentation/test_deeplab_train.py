"""Training DeepLabv3+: data selection, augmentation, class weights, deterministic resume, the command."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from semloc.core.errors import DatasetError, SemlocError
from semloc.plugins.segmentation import deeplab_train as T

TINY_ARCH = {"backbone": "mobilenetv2", "width_mult": 0.35, "aspp_channels": 16, "low_project": 8}


def _conf(world, out, **kw):
    base = dict(data=[str(world)], out=str(out), select={"db": 4, "day": 2}, val_fraction=0.2, arch=TINY_ARCH,
                epochs=2, batch_size=2, crop=[64, 96], scale_range=[0.3, 0.4], lr=3e-3, seed=3)
    return T.TrainConf(**{**base, **kw})


def test_selection_caps_training_images_and_holds_out_per_condition(tiny_world, tmp_path):
    train, val = T.load_samples(_conf(tiny_world, tmp_path))
    conds = [s.condition for s in train]
    assert conds.count("db") == 4 and conds.count("day") == 2
    assert {s.condition for s in val} == {"db", "day"}
    assert not {s.name for s in train} & {s.name for s in val}
    assert all(s.labels.shape == s.rgb.shape[:2] for s in train + val)
    with pytest.raises(DatasetError, match="midnight"):
        T.load_samples(_conf(tiny_world, tmp_path, select={"midnight": None}))


def test_augmentation_shapes_void_padding_and_night_darkening(tiny_world, tmp_path):
    conf = _conf(tiny_world, tmp_path, crop=[200, 300], scale_range=[0.5, 0.5], color_aug=0.0, night_aug=0.0)
    s = T.load_samples(conf)[0][0]
    rgb, lab = T.augment(s, conf, np.random.default_rng(0))
    assert rgb.shape == (200, 300, 3) and lab.shape == (200, 300)
    # 320x240 scaled by 0.5 fills 160x120 of the crop (left or, flipped, right); the rest is void padding
    assert (lab[120:] == 255).all() and ((lab[:, 160:] == 255).all() or (lab[:, :140] == 255).all())
    assert set(np.unique(lab[:120])) - {255} <= set(np.unique(s.labels))
    night = T.night_like(s.rgb, np.random.default_rng(1))
    assert night.shape == s.rgb.shape and night.mean() < 0.6 * s.rgb.mean()


def test_class_weights_favour_rare_classes():
    a = T.Sample("a", "db", np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), np.uint8))
    a.labels[:1, :2] = 5           # 2 pole pixels vs 98 road pixels
    w = T.class_weights([a], 19).numpy()
    assert w[5] > 1 > w[0] and w[7] == 1.0   # absent classes keep weight 1


def test_resume_after_interruption_equals_an_uninterrupted_run(tiny_world, tmp_path):
    torch.set_num_threads(1)
    whole = T.train(_conf(tiny_world, tmp_path / "whole"))

    def interrupt(epoch, stats):
        if epoch == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        T.train(_conf(tiny_world, tmp_path / "cut"), on_epoch_end=interrupt)
    assert torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["epoch"] == 0
    resumed = T.train(_conf(tiny_world, tmp_path / "cut"))
    a, b = whole["model"].state_dict(), resumed["model"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert whole["history"] == resumed["history"] and len(resumed["history"]) == 2
    report = json.loads((tmp_path / "cut" / "report.json").read_text())
    assert set(report["held_out"]) == {"db", "day", "all"} and 0 <= report["held_out"]["all"]["miou"] <= 1
    with pytest.raises(SemlocError, match="another training config"):
        T.train(_conf(tiny_world, tmp_path / "cut", lr=1e-2))


def test_exported_model_loads_as_a_segmenter(tiny_world, tmp_path):
    import semloc
    from semloc.core.io.dataset import Dataset

    T.train(_conf(tiny_world, tmp_path, epochs=1))
    assert torch.load(tmp_path / "model.pt", weights_only=True)["model_state"]["classifier.classifier.3.weight"].dtype == torch.float16
    seg = semloc.create("segmentation", "deeplabv3plus", weights=str(tmp_path / "model.pt"))
    assert seg.model.arch.width_mult == 0.35   # the architecture travels with the file
    ds = Dataset.open(tiny_world)
    lab = seg.segment(ds.image(ds.database[0].name))
    assert lab.labels.shape == (240, 320) and lab.labels.max() < 19


def test_train_segmenter_command(tiny_world, tmp_path, capsys):
    from semloc.cli import main

    arch = [f"arch.{k}={v}" for k, v in TINY_ARCH.items()]
    rc = main(["train-segmenter", f"data=[{tiny_world}]", f"out={tmp_path}", "epochs=1", "batch_size=2",
               "crop=[64,96]", "select={db: 3}", *arch])
    assert rc == 0 and (tmp_path / "model.pt").exists() and (tmp_path / "last.pt").exists()
    assert "held-out mIoU" in capsys.readouterr().out
    assert main(["train-segmenter", f"data=[{tiny_world}]", f"out={tmp_path / 'x'}", "select={nowhere: 3}"]) == 2


def test_rare_class_crops_centre_on_rare_pixels():
    lab = np.zeros((200, 300), np.uint8)
    lab[150:152, 280:283] = 7                      # a tiny traffic sign in a corner
    s = T.Sample("a", "db", np.zeros((200, 300, 3), np.uint8), lab)
    conf = T.TrainConf(data=["x"], select={"db": None}, crop=[64, 64], scale_range=[1.0, 1.0], rare_crop=1.0, color_aug=0, night_aug=0)
    w = T.class_weights([s], 19).numpy() ** 4
    rng = np.random.default_rng(0)
    hits = sum(7 in T.augment(s, conf, rng, w)[1] for _ in range(20))
    plain = T.TrainConf(data=["x"], select={"db": None}, crop=[64, 64], scale_range=[1.0, 1.0], color_aug=0, night_aug=0)
    base = sum(7 in T.augment(s, plain, rng, w)[1] for _ in range(200)) / 10
    assert hits >= 18 and base < 10    # random crops rarely contain it


def test_the_night_recipe_is_30_night_images_and_120_day_replays():
    from omegaconf import OmegaConf

    import semloc
    from semloc.core.config import conf_from_options

    cfg = semloc.compose("train-segmenter", ["recipe=night_finetune", "data=[w]", "out=o", "init=day.pt"])
    opts = OmegaConf.to_container(cfg, resolve=True)
    opts.pop("num_threads")
    conf = conf_from_options(T.TrainConf, opts, "train-segmenter")
    assert conf.select == {"night": 30, "db": 90, "day": 30} and conf.init == "day.pt"   # the recipe's, not merged with defaults
    assert conf.lr < T.TrainConf.lr and conf.class_weight_max == 3.0


def test_class_weight_cap_and_rare_crop_power_are_options():
    rng = np.random.default_rng(0)
    lab = np.zeros((40, 40), np.uint8)
    lab[:2, :2] = 5                     # a rare class: 0.25 % of the pixels
    lab[20:] = 2
    s = T.Sample("a", "db", rng.integers(0, 255, (40, 40, 3), dtype=np.uint8), lab)
    w5, w3 = T.class_weights([s], 19, 5.0).numpy(), T.class_weights([s], 19, 3.0).numpy()
    assert w5[5] == 5.0 and w3[5] == 3.0 and w5[0] == w3[0]
    with pytest.raises(ValueError, match="class_weight_max"):
        T.TrainConf(data=["x"], select={"db": None}, class_weight_max=0.1)
