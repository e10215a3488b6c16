"""ESPNetv2 (Cityscapes) against its authors' code: logits and labels on real street photos, the loader,
the label mapping and the segmenter's output."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import semloc
from semloc.core.errors import MissingWeightsError, SemlocError
from semloc.core.types import Camera, Image
from semloc.plugins.segmentation import espnetv2 as E

WEIGHTS = "reference/official_weights/sacmehta_espnetv2/espnetv2_s_2.0_city_1024x512.pth"
PARITY = Path(__file__).parents[2] / "fixtures" / "official" / "espnetv2_parity.npz"


@pytest.fixture(scope="module")
def model(shared):
    return E.load_model(shared / WEIGHTS)


def _photo(shared, rel):
    import cv2

    return cv2.imread(str(shared / rel), cv2.IMREAD_COLOR)[:, :, ::-1].copy()


def test_logits_and_labels_equal_the_authors_code_on_four_street_photos(shared, model):
    """tests/fixtures/official/make_espnetv2_parity.py ran the authors' model (sacmehta/EdgeNets @ 2b232d3)
    with their preprocessing on four Aachen photos: logits within float tolerance on a 32-pixel grid, and
    the same label at every pixel of the 1024 x 512 map."""
    ref = np.load(PARITY)
    for i, rel in enumerate(ref["images"]):
        x = E.preprocess(_photo(shared, str(rel)), (1024, 512))
        with torch.no_grad():
            logits = model(x)[0]
        np.testing.assert_allclose(logits[:, ::32, ::32].numpy(), ref[f"logits{i}"], rtol=1e-4, atol=1e-4)
        labels = logits.argmax(0).byte().numpy()
        assert labels.shape == (512, 1024)
        assert (labels != ref[f"labels{i}"]).sum() == 0, rel


def test_segmenter_maps_background_to_void_and_returns_the_images_size(shared, monkeypatch):
    """segmentation=espnetv2: train ids 0-18 as they are, the 20th output (background) void; the label
    map has the image's size (nearest from the network's 1024 x 512, as the authors resize it)."""
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(shared / "reference" / "official_weights" / "sacmehta_espnetv2"))
    seg = semloc.create("segmentation", "espnetv2")
    assert np.array_equal(E.to_train_ids(np.array([0, 5, 18, 19])), [0, 5, 18, 255])
    ref = np.load(PARITY)
    pixels = _photo(shared, str(ref["images"][0]))
    out = seg.segment(Image("a.jpg", pixels, Camera("SIMPLE_PINHOLE", pixels.shape[1], pixels.shape[0], [1000, 800, 533])))
    assert out.labels.shape == pixels.shape[:2] and not out.oracle
    from PIL import Image as PILImage

    want = E.to_train_ids(np.asarray(PILImage.fromarray(ref["labels0"]).resize(pixels.shape[1::-1], PILImage.NEAREST)))
    assert np.array_equal(out.labels, want)
    assert set(np.unique(out.labels).tolist()) <= set(range(19)) | {255}


def test_own_size_mode_and_bad_options(shared, monkeypatch, tmp_path):
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(shared / "reference" / "official_weights" / "sacmehta_espnetv2"))
    x = E.preprocess(np.zeros((481, 650, 3), np.uint8), None)      # the authors' demo: sizes down to 32
    assert x.shape == (1, 3, 480, 640)
    with pytest.raises(ValueError, match="multiples of 16"):
        semloc.create("segmentation", "espnetv2", input_size=[1000, 500])
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(MissingWeightsError, match="semloc weights get=espnetv2_city source=FILE"):
        semloc.create("segmentation", "espnetv2")
    bad = tmp_path / "bad.pth"
    torch.save({"level1.conv.weight": torch.zeros(1)}, bad)
    with pytest.raises(SemlocError, match="does not fit ESPNetv2"):
        E.load_model(bad)
    with pytest.raises(ValueError, match="multiples of 16"):
        E.ESPNetv2Seg()(torch.zeros(1, 3, 100, 200))


def test_night_recipe_fine_tunes_the_authors_model_and_the_export_loads(shared, tiny_world, tmp_path, capsys):
    """`semloc train-segmenter recipe=night_finetune init=<the authors' file>` (the paper's night fine-tuning,
    here one epoch on a few images of the tiny world): ESPNetv2 trains, its float16 export loads as
    segmentation=espnetv2, the weights moved, and DeepLabv3+ refuses the file by name."""
    from semloc.cli import main

    init = shared / WEIGHTS
    rc = main(["train-segmenter", "recipe=night_finetune", f"init={init}", f"data=[{tiny_world}]", f"out={tmp_path}",
               "epochs=1", "batch_size=2", "crop=[64,96]", "select={db: 3, day: 2}", "eval_every=1"])
    assert rc == 0 and "held-out mIoU" in capsys.readouterr().out
    ckpt = torch.load(tmp_path / "model.pt", weights_only=True)
    assert ckpt["arch"] == {"family": "espnetv2", "num_classes": 20}
    assert ckpt["model_state"]["bu_dec_l4.merge_layer.3.weight"].dtype == torch.float16
    seg = semloc.create("segmentation", "espnetv2", weights=str(tmp_path / "model.pt"), input_size=None)
    before = torch.load(init, map_location="cpu", weights_only=True)
    moved = [k for k, v in seg.model.state_dict().items() if v.is_floating_point() and not torch.allclose(v, before[k], atol=1e-3)]
    assert len(moved) > 100                                   # fine-tuned, not the file it started from
    from semloc.core.io.dataset import Dataset

    ds = Dataset.open(tiny_world)
    lab = seg.segment(ds.image(ds.database[0].name))
    assert lab.labels.shape == (240, 320) and set(np.unique(lab.labels).tolist()) <= set(range(19)) | {255}
    with pytest.raises(SemlocError, match="espnetv2 model, not DeepLabv3"):
        semloc.create("segmentation", "deeplabv3plus", weights=str(tmp_path / "model.pt"))
