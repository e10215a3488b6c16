"""What a map was built from (core/mapping/fingerprint.py), on a dataset written by hand: each input file by
its bytes (not its time), the recorded hash reused for an unchanged file, the files a component reads where
it reads them, what `explain` says changed, and the fingerprint file written whole.

test_map_reliability.py covers the part/input table on a hand-made fingerprint and the end-to-end refusal
by localize; this file covers the fingerprint of files on disk."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from semloc.core.io.dataset import Dataset
from semloc.core.mapping import fingerprint
from semloc.core.types import Camera, ImageRecord, Pose

CAM = Camera("PINHOLE", 4, 3, np.array([2.0, 2.5, 2.0, 1.5]))
PARTS = ("features/rootsift", "retrieval", "semantics", "map", "mvs")


def _write(path: Path, data: bytes) -> bytes:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return data


def _dataset(root: Path) -> Dataset:
    """Two database images; a has a depth and a label file, b neither and no pose; a two-file SfM model."""
    _write(root / "images" / "db" / "a.png", b"image a " * 8)
    _write(root / "images" / "db" / "b.png", b"image b " * 8)
    _write(root / "depth" / "db" / "a.npy", b"depth a " * 4)
    _write(root / "semantics" / "db" / "a.png", b"labels a" * 4)
    _write(root / "sparse" / "cameras.bin", b"cams")
    _write(root / "sparse" / "points3D.bin", b"points")
    (root / "sparse" / "subfolder").mkdir()
    recs = [ImageRecord("db/a.png", CAM, Pose(np.array([2.0, 0, 0, 0]), np.array([1.0, 2.0, 3.0]))),
            ImageRecord("db/b.png", CAM, None)]
    return Dataset(root, recs, [], {}, None)


def _touch(path: Path, seconds: int = 1) -> None:
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + seconds * 10**9))


def _rewrite_same_size(path: Path) -> None:
    """Other bytes of the same length, with a later time (as a real edit has)."""
    old = path.read_bytes()
    path.write_bytes(bytes(255 - b for b in old))
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 5 * 10**9))


def _entry(path: Path) -> dict:
    data = path.read_bytes()
    return {"size": len(data), "mtime_ns": path.stat().st_mtime_ns, "sha1": hashlib.sha1(data).hexdigest()}


def test_each_input_is_recorded_by_its_size_time_and_content(tmp_path):
    ds = _dataset(tmp_path)
    fp = fingerprint.of_dataset(ds)
    assert fp["version"] == fingerprint.VERSION and set(fp["images"]) == {"db/a.png", "db/b.png"}
    a, b = fp["images"]["db/a.png"], fp["images"]["db/b.png"]
    assert a["image"] == _entry(tmp_path / "images/db/a.png")
    assert a["image"]["size"] == 64 and a["image"]["sha1"] == hashlib.sha1(b"image a " * 8).hexdigest()
    assert a["depth"] == _entry(tmp_path / "depth/db/a.npy")          # depth/<name>.npy beside images/<name>.png
    assert a["semantics"] == _entry(tmp_path / "semantics/db/a.png")
    assert b["depth"] is None and b["semantics"] is None                # absent files
    assert a["camera"] == ["PINHOLE", 4, 3, 2.0, 2.5, 2.0, 1.5]
    assert a["pose"] == [1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0]              # the unit quaternion
    assert b["pose"] is None
    assert fp["sparse"] == {"cameras.bin": _entry(tmp_path / "sparse/cameras.bin"),
                            "points3D.bin": _entry(tmp_path / "sparse/points3D.bin")}     # files only
    assert json.loads(json.dumps(fp)) == fp                             # JSON as it is


def test_the_digest_follows_the_bytes_not_the_file_time(tmp_path):
    ds = _dataset(tmp_path)
    fp0 = fingerprint.of_dataset(ds)
    image = tmp_path / "images" / "db" / "a.png"
    _touch(image)
    fp1 = fingerprint.of_dataset(ds, fp0)
    assert fp1["images"]["db/a.png"]["image"]["mtime_ns"] == fp0["images"]["db/a.png"]["image"]["mtime_ns"] + 10**9
    assert all(fingerprint.digest(fp0, p) == fingerprint.digest(fp1, p) for p in PARTS)
    assert fingerprint.same_content(fp0, fp1)
    _rewrite_same_size(image)                                           # the same size: the content tells
    fp2 = fingerprint.of_dataset(ds, fp1)
    assert fp2["images"]["db/a.png"]["image"]["sha1"] == hashlib.sha1(image.read_bytes()).hexdigest()
    assert all(fingerprint.digest(fp1, p) != fingerprint.digest(fp2, p) for p in PARTS)
    assert not fingerprint.same_content(fp1, fp2)
    assert fingerprint.explain(fp1, fp2, "features/rootsift") == "1 image file(s) changed (e.g. db/a.png)"


@pytest.mark.parametrize("path, parts, words", [
    ("semantics/db/a.png", {"semantics", "map"}, "1 label file(s) changed (e.g. db/a.png)"),
    ("depth/db/a.npy", {"map"}, "1 depth file(s) changed (e.g. db/a.png)"),
    ("sparse/points3D.bin", {"map", "mvs"}, "the SfM model (sparse/) changed"),
])
def test_which_part_a_changed_file_makes_stale_and_what_explain_says(tmp_path, path, parts, words):
    ds = _dataset(tmp_path)
    before = fingerprint.of_dataset(ds)
    _rewrite_same_size(tmp_path / path)
    after = fingerprint.of_dataset(ds, before)
    assert {p for p in PARTS if fingerprint.digest(before, p) != fingerprint.digest(after, p)} == parts
    for p in parts:
        assert fingerprint.explain(before, after, p) == words


def test_a_new_depth_file_and_a_removed_image_are_changes(tmp_path):
    ds = _dataset(tmp_path)
    before = fingerprint.of_dataset(ds)
    _write(tmp_path / "depth" / "db" / "b.npy", b"new depth")
    after = fingerprint.of_dataset(ds, before)
    assert after["images"]["db/b.png"]["depth"]["size"] == 9
    assert fingerprint.digest(before, "map") != fingerprint.digest(after, "map")
    assert fingerprint.digest(before, "semantics") == fingerprint.digest(after, "semantics")
    assert fingerprint.explain(before, after, "map") == "1 depth file(s) changed (e.g. db/b.png)"
    fewer = Dataset(tmp_path, ds.database[:1], [], {}, None)
    gone = fingerprint.of_dataset(fewer, after)
    assert fingerprint.explain(after, gone, "retrieval") == "1 database image(s) no longer in the dataset (e.g. db/b.png)"


def test_explain_lists_every_difference_in_the_order_of_the_inputs(tmp_path):
    ds = _dataset(tmp_path)
    before = fingerprint.of_dataset(ds)
    for p in ("images/db/b.png", "semantics/db/a.png", "sparse/cameras.bin"):
        _rewrite_same_size(tmp_path / p)
    after = fingerprint.of_dataset(ds, before)
    assert fingerprint.explain(before, after, "map") == ("1 image file(s) changed (e.g. db/b.png); "
                                                         "1 label file(s) changed (e.g. db/a.png); "
                                                         "the SfM model (sparse/) changed")
    old = dict(before, version=fingerprint.VERSION + 1)
    assert fingerprint.explain(old, after, "map") == "the map records no fingerprint of the data it was built from"


def test_an_unchanged_file_keeps_its_recorded_hash_and_is_not_read(tmp_path):
    """As rsync and git: size and time unchanged, the recorded hash stands (here a made-up one shows it)."""
    ds = _dataset(tmp_path)
    fp = fingerprint.of_dataset(ds)
    fp["images"]["db/a.png"]["image"]["sha1"] = "recorded"
    fp["sparse"]["points3D.bin"]["sha1"] = "recorded too"
    again = fingerprint.of_dataset(ds, fp)
    assert again["images"]["db/a.png"]["image"]["sha1"] == "recorded"
    assert again["sparse"]["points3D.bin"]["sha1"] == "recorded too"
    true_sha1 = hashlib.sha1(b"image a " * 8).hexdigest()
    _touch(tmp_path / "images" / "db" / "a.png")                      # touched: read and hashed again
    assert fingerprint.of_dataset(ds, fp)["images"]["db/a.png"]["image"]["sha1"] == true_sha1
    fp["version"] = fingerprint.VERSION + 1                             # a fingerprint of another version: no reuse
    other = fingerprint.of_dataset(ds, fp)
    assert other["sparse"]["points3D.bin"]["sha1"] == hashlib.sha1(b"points").hexdigest()


def test_the_same_data_in_another_folder_has_the_same_content(tmp_path):
    ds = _dataset(tmp_path / "one")
    shutil.copytree(tmp_path / "one", tmp_path / "two")                 # new file times
    for f in (tmp_path / "two").rglob("*"):
        if f.is_file():
            _touch(f, 7)
    copy = Dataset(tmp_path / "two", ds.database, [], {}, None)
    a, b = fingerprint.of_dataset(ds), fingerprint.of_dataset(copy)
    assert a != b and fingerprint.same_content(a, b)
    assert not fingerprint.same_content(a, dict(b, version=fingerprint.VERSION + 1))


def test_label_and_depth_files_are_read_where_the_components_read_them(tmp_path):
    ds = _dataset(tmp_path)
    elsewhere = _write(tmp_path / "labels2" / "a.png", b"other labels")
    ws_depth = _write(tmp_path / "ws" / "a.geometric.bin", b"colmap depth")
    labels = {"db/a.png": tmp_path / "labels2" / "a.png", "db/b.png": None}     # None: no label file read
    depths = {"db/a.png": tmp_path / "ws" / "a.geometric.bin", "db/b.png": None}  # None: DATASET/depth/
    fp = fingerprint.of_dataset(ds, label_path=labels.get, depth_path=depths.get)
    a, b = fp["images"]["db/a.png"], fp["images"]["db/b.png"]
    assert a["semantics"]["sha1"] == hashlib.sha1(elsewhere).hexdigest()
    assert a["depth"]["sha1"] == hashlib.sha1(ws_depth).hexdigest()
    assert b["semantics"] is None and b["depth"] is None

    class Comps:                                  # what of_components reads off the components
        class segmentation:
            path_for = staticmethod(labels.get)

        class map:
            pass                                  # a builder without depth_path_for reads DATASET/depth/

    fc = fingerprint.of_components(ds, Comps)
    assert fc["images"]["db/a.png"]["semantics"]["sha1"] == hashlib.sha1(elsewhere).hexdigest()
    assert fc["images"]["db/a.png"]["depth"]["sha1"] == hashlib.sha1(b"depth a " * 4).hexdigest()


def test_write_then_read_and_unreadable_files_read_as_none(tmp_path):
    fp = fingerprint.of_dataset(_dataset(tmp_path / "ds"))
    path = tmp_path / "map" / "database.json"
    fingerprint.write(path, fp)
    assert fingerprint.read(path) == fp
    assert sorted(p.name for p in path.parent.iterdir()) == ["database.json"]
    assert fingerprint.read(tmp_path / "absent.json") is None
    (tmp_path / "bad.json").write_bytes(b'{"version": 1, "images": {')      # cut short
    assert fingerprint.read(tmp_path / "bad.json") is None
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    assert fingerprint.read(tmp_path / "bin.json") is None


def test_a_write_that_fails_half_way_leaves_the_previous_fingerprint(tmp_path, monkeypatch):
    fp = fingerprint.of_dataset(_dataset(tmp_path / "ds"))
    path = tmp_path / "map" / "database.json"
    fingerprint.write(path, fp)
    changed = dict(fp, sparse={})

    def half_then_fail(self, data):
        with open(self, "wb") as fh:
            fh.write(data[: len(data) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", half_then_fail)
    with pytest.raises(OSError, match="No space left"):
        fingerprint.write(path, changed)
    monkeypatch.undo()
    assert fingerprint.read(path) == fp
    assert sorted(p.name for p in path.parent.iterdir()) == ["database.json"]
