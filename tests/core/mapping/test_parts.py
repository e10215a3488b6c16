"""Which map part a config builds (core/mapping/parts.py): each part's config hash, the same for the same
data in another folder, changed by exactly the options the part depends on, with weight files hashed by
their content; and the build options map.json records, with the dataset folder written as ${dataset.path}."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

import semloc
from semloc.core.io.weights import shipped_model_path
from semloc.core.mapping.parts import map_build_config, part_hashes, weights_digest

#: no part of these needs a downloaded file: the shipped segmenter, DenseVLAD (no weights), RootSIFT
BASE = ("segmentation=synth", "retrieval=densevlad")


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """Two existing dataset folders (empty: nothing here reads the data)."""
    root = tmp_path_factory.mktemp("parts")
    a, b = root / "a" / "world", root / "elsewhere" / "copy"
    a.mkdir(parents=True)
    b.mkdir(parents=True)
    return a, b


def _cfg(dataset, *overrides):
    parent = Path(dataset).parent
    return semloc.compose("localize", [f"dataset.path={dataset}", f"map_dir={parent / 'map'}", f"out={parent / 'res'}",
                                       *BASE, *overrides])


def _changed(a: dict, b: dict) -> set[str]:
    assert set(a) == set(b)
    return {k for k in a if a[k] != b[k]}


def test_the_parts_of_the_default_pipeline(worlds):
    h = part_hashes(_cfg(worlds[0]))
    assert set(h) == {"features/rootsift", "retrieval", "semantics", "map"}
    assert all(len(v) == 16 and int(v, 16) >= 0 for v in h.values())
    assert len(set(h.values())) == 4


@pytest.mark.parametrize("segmentation", ["synth", "label_files"])
def test_the_same_config_with_the_dataset_in_another_folder_gives_the_same_hashes(worlds, segmentation):
    """label_files reads DATASET/semantics/ (its root is ${dataset.path}): the folder's name is not the data."""
    a, b = worlds
    ha = part_hashes(_cfg(a, f"segmentation={segmentation}"))
    hb = part_hashes(_cfg(b, f"segmentation={segmentation}"))
    assert ha == hb


def test_a_label_folder_other_than_the_dataset_is_part_of_the_hash(worlds):
    """The control of the test above: a root that is not the dataset folder is hashed as the path it is."""
    a, b = worlds
    own = part_hashes(_cfg(a, "segmentation=label_files"))
    other = part_hashes(_cfg(a, "segmentation=label_files", f"segmentation.root={b}"))
    assert _changed(own, other) == {"semantics", "map"}


def test_a_feature_option_changes_that_feature_only(worlds):
    a = worlds[0]
    base = part_hashes(_cfg(a))
    fewer = part_hashes(_cfg(a, "features.rootsift.max_keypoints=1000"))
    assert _changed(base, fewer) == {"features/rootsift"}
    # the matcher is the query half's: the stored features do not depend on it
    ratio = part_hashes(_cfg(a, "features.rootsift.matcher.ratio_test=0.7"))
    assert ratio == base


def test_each_feature_of_a_hybrid_pipeline_has_its_own_hash(worlds):
    a = worlds[0]
    base = part_hashes(_cfg(a, "features=[rootsift,sift]"))
    assert {"features/rootsift", "features/sift"} <= set(base)
    changed = part_hashes(_cfg(a, "features=[rootsift,sift]", "features.sift.max_keypoints=100"))
    assert _changed(base, changed) == {"features/sift"}


def test_segmentation_changes_the_semantics_and_the_map(worlds):
    a = worlds[0]
    synth = part_hashes(_cfg(a))
    labels = part_hashes(_cfg(a, "segmentation=label_files"))
    assert _changed(synth, labels) == {"semantics", "map"}


def test_a_map_option_changes_the_map_only(worlds):
    a = worlds[0]
    assert _changed(part_hashes(_cfg(a, "map=depth")), part_hashes(_cfg(a, "map=mvs"))) == {"map"}


def test_a_retrieval_option_changes_retrieval_only(worlds):
    a = worlds[0]
    assert _changed(part_hashes(_cfg(a)), part_hashes(_cfg(a, "retrieval.step=7"))) == {"retrieval"}


def test_a_weights_option_is_hashed_by_the_file_content(worlds, tmp_path, monkeypatch):
    a = worlds[0]
    one, two, other = tmp_path / "one.pth", tmp_path / "renamed" / "two.pth", tmp_path / "other.pth"
    two.parent.mkdir()
    one.write_bytes(b"weights v1" * 100)
    two.write_bytes(b"weights v1" * 100)
    other.write_bytes(b"weights v2" * 100)          # same size, other bytes

    def feat(weights) -> dict:
        return part_hashes(_cfg(a, "features=[superpoint]", f"features.superpoint.weights={weights}"))

    h1, h2, h3 = feat(one), feat(two), feat(other)
    assert h1 == h2                                  # the same weights under another name, in another folder
    assert _changed(h1, h3) == {"features/superpoint"}
    # the catalogue's file in the weights cache is the same bytes: the same config
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path / "cache"))
    (tmp_path / "cache").mkdir()
    shutil.copyfile(one, tmp_path / "cache" / "superpoint_v1.pth")
    assert feat("official:superpoint") == h1
    # a file that is not there is hashed by its name: two missing names differ, and differ from a file
    missing_a, missing_b = feat(tmp_path / "nope_a.pth"), feat(tmp_path / "nope_b.pth")
    assert missing_a["features/superpoint"] != missing_b["features/superpoint"]
    assert h1["features/superpoint"] not in (missing_a["features/superpoint"], missing_b["features/superpoint"])


def test_weights_digest_is_the_sha1_of_the_file_named(tmp_path, monkeypatch):
    f = tmp_path / "w.pt"
    f.write_bytes(b"abc")
    assert weights_digest(str(f)) == "a9993e364706816aba3e25717850c26c9cd0d89d"     # SHA-1("abc"), FIPS 180
    shipped = shipped_model_path("synth_night")
    assert weights_digest("semloc:synth_night") == hashlib.sha1(shipped.read_bytes()).hexdigest()
    monkeypatch.setenv("SEMLOC_WEIGHTS_DIR", str(tmp_path))
    (tmp_path / "xfeat.pt").write_bytes(b"")
    assert weights_digest("official:xfeat") == "da39a3ee5e6b4b0d3255bfef95601890afd80709"  # SHA-1 of nothing
    # names no file: None (the component's loader says what is missing)
    for spec in (None, "", 3, str(tmp_path / "absent.pt"), str(tmp_path), "official:no_such_model", "official:disk"):
        assert weights_digest(spec) is None, spec


def test_map_build_config_writes_the_dataset_folder_as_a_reference(worlds):
    a, b = worlds
    cfg = _cfg(a, "segmentation=label_files")
    rec = map_build_config(cfg)
    assert set(rec) == {"pipeline", "segmentation_auto", "features", "retrieval", "segmentation", "map"}
    assert rec["pipeline"] == "default" and rec["segmentation_auto"] is False
    assert rec["segmentation"]["name"] == "label_files" and rec["segmentation"]["root"] == "${dataset.path}"
    # the options themselves, resolved (conf/features/rootsift.yaml, conf/retrieval/densevlad.yaml, seed=0)
    assert rec["features"]["rootsift"]["max_keypoints"] == 4096
    assert rec["features"]["rootsift"]["matcher"]["ratio_test"] == 0.8
    assert rec["retrieval"]["name"] == "densevlad" and rec["retrieval"]["step"] == 5 and rec["retrieval"]["seed"] == 0
    assert str(a) not in repr(rec)
    assert map_build_config(_cfg(b, "segmentation=label_files")) == rec        # the same map, elsewhere


def test_map_build_config_rewrites_the_dataset_folder_only(worlds):
    a, _ = worlds
    slash = map_build_config(_cfg(f"{a}/", "segmentation=label_files"))       # dataset.path=DIR/ is DIR
    assert slash["segmentation"]["root"] == "${dataset.path}"
    sub = map_build_config(_cfg(a, "segmentation=label_files", f"segmentation.root={a}/labels"))
    assert sub["segmentation"]["root"] == f"{a}/labels"                     # a folder inside it is a path
