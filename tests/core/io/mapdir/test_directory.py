"""MapDir: map.json's parts (config hash, data digest, done flag) through their life cycle, adopting a part
from another map, the lock around a build, and the repair of damaged files. map.json and the map's files are
read back with json, h5py and the byte contents, not with MapDir."""
from __future__ import annotations

import json
import logging
import os
import re
import socket
from pathlib import Path

import h5py
import numpy as np
import pytest

from semloc.core.errors import SemlocError
from semloc.core.io.mapdir import FORMAT_VERSION, MapDir, SemanticPoints, config_hash, write_points_ply
from semloc.core.io.mapdir import lock as lock_module


def _disk(path: Path) -> dict:
    return json.loads((path / "map.json").read_text())


def _points(n: int = 4) -> SemanticPoints:
    z = np.zeros(n)
    return SemanticPoints(np.arange(3 * n, dtype=np.float64).reshape(n, 3), np.ones(n, np.uint8), z, z + 1, np.zeros((n, 3)), z,
                          np.ones(n, np.int64), np.zeros((n, 3)), z)


def _built_map(path: Path) -> MapDir:
    """A finished map written by hand: every part's file valid, every part done."""
    md = MapDir(path)
    with h5py.File(path / "features.h5", "w") as f:
        for kind in ("sift", "disk"):
            f[f"{kind}/db|1.png/keypoints"] = np.zeros((2, 2), np.float32)
    for name in ("semantics.h5", "depth.h5", "visibility.h5"):
        with h5py.File(path / name, "w") as f:
            f["db|1.png"] = np.arange(4)
    write_points_ply(path / "points.ply", _points())
    np.savez(path / "retrieval.npz", descriptors=np.eye(3))
    for part in ("features/sift", "features/disk", "semantics", "map", "retrieval"):
        md.begin_part(part, f"hash-{part}", "data")
        md.finish_part(part)
    return md


def _done(md: MapDir) -> list[str]:
    return sorted(p for p, v in _disk(md.path)["parts"].items() if v.get("done"))


ALL_PARTS = ["features/disk", "features/sift", "map", "retrieval", "semantics"]


# -- map.json --------------------------------------------------------------------------------------

def test_a_new_map_directory_is_created_and_writes_map_json_on_the_first_change(tmp_path):
    md = MapDir(tmp_path / "a" / "map")
    assert md.path.is_dir() and not (md.path / "map.json").exists()
    assert md.meta == {"format_version": FORMAT_VERSION, "parts": {}}
    md.begin_part("retrieval", "h1")
    assert _disk(md.path) == {"format_version": FORMAT_VERSION, "parts": {"retrieval": {"hash": "h1", "data": None, "done": False}}}


@pytest.mark.parametrize("text", ["{", "", "\x00\x01garbage", '{"format_version": 1}', '{"format_version": 1, "parts": []}'],
                         ids=["cut", "empty", "garbage", "no-parts", "parts-not-a-table"])
def test_a_damaged_map_json_is_an_error_for_a_reader_and_a_fresh_start_for_a_builder(tmp_path, text, caplog):
    (tmp_path / "map.json").write_text(text)
    with pytest.raises(SemlocError) as exc:
        MapDir(tmp_path, strict=True)
    msg = str(exc.value)
    assert msg.startswith(f"{tmp_path / 'map.json'} is damaged (") and "semloc build-map" in msg
    with pytest.raises(SemlocError, match="map.json is damaged"):
        MapDir.open_existing(tmp_path)
    with caplog.at_level(logging.WARNING):
        md = MapDir(tmp_path)
    assert md.meta == {"format_version": FORMAT_VERSION, "parts": {}}
    assert any(str(tmp_path / "map.json") in r.getMessage() and "rebuilt" in r.getMessage() for r in caplog.records)
    md.begin_part("semantics", "h")
    assert _disk(tmp_path)["parts"] == {"semantics": {"hash": "h", "data": None, "done": False}}


@pytest.mark.parametrize("text", ["[]", "null", "7"])
@pytest.mark.parametrize("strict", [True, False], ids=["reader", "builder"])
def test_a_map_json_that_is_not_an_object_is_damaged(tmp_path, text, strict):
    (tmp_path / "map.json").write_text(text)
    if strict:
        with pytest.raises(SemlocError, match="map.json is damaged"):
            MapDir(tmp_path, strict=True)
    else:
        assert MapDir(tmp_path).meta == {"format_version": FORMAT_VERSION, "parts": {}}   # every part rebuilt


def test_another_format_version_is_refused_even_by_a_builder(tmp_path):
    (tmp_path / "map.json").write_text(json.dumps({"format_version": FORMAT_VERSION + 1, "parts": {}}))
    for strict in (True, False):
        with pytest.raises(SemlocError) as exc:
            MapDir(tmp_path, strict=strict)
        assert str(exc.value) == f"{tmp_path} has map format {FORMAT_VERSION + 1}, semloc reads {FORMAT_VERSION}: rebuild it"


def test_open_existing_needs_a_map_json(tmp_path):
    with pytest.raises(SemlocError, match=r"is not a semloc map \(no map.json\); build it with `semloc build-map"):
        MapDir.open_existing(tmp_path)
    MapDir(tmp_path).begin_part("map", "h")
    assert MapDir.open_existing(tmp_path).meta["parts"]["map"]["hash"] == "h"


def test_reload_reads_what_another_writer_saved(tmp_path):
    a, b = MapDir(tmp_path), MapDir(tmp_path)
    b.begin_part("map", "h")
    assert "map" not in a.meta["parts"]
    a.reload()
    assert a.meta["parts"]["map"] == {"hash": "h", "data": None, "done": False}


# -- parts -----------------------------------------------------------------------------------------

def test_a_part_is_done_only_with_its_config_hash_and_data_digest(tmp_path):
    md = MapDir(tmp_path)
    assert md.begin_part("semantics", "h1", "d1") is False             # nothing to resume in a new map
    assert not md.part_done("semantics", "h1") and md.part_data("semantics") == "d1"
    md.finish_part("semantics", {"seconds": 3.0, "builder": "x"})
    assert _disk(tmp_path)["parts"]["semantics"] == {"hash": "h1", "data": "d1", "done": True, "seconds": 3.0, "builder": "x"}
    again = MapDir(tmp_path)                                         # as the next command reads it
    assert again.part_done("semantics", "h1") and again.part_done("semantics", "h1", "d1")
    assert not again.part_done("semantics", "h1", "d2")               # built from other data
    assert not again.part_done("semantics", "h2") and not again.part_done("semantics", "h2", "d1")
    assert not again.part_done("map", "h1") and again.part_data("map") is None
    assert again.require("semantics")["hash"] == "h1"
    with pytest.raises(SemlocError, match="has no finished part 'map'; run `semloc build-map`"):
        again.require("map")


def test_begin_part_resumes_only_the_same_config_and_data_and_marks_the_part_unfinished(tmp_path):
    md = MapDir(tmp_path)
    md.begin_part("map", "h", "d")
    md.finish_part("map")
    assert md.begin_part("map", "h", "d") is True
    assert _disk(tmp_path)["parts"]["map"] == {"hash": "h", "data": "d", "done": False}
    with pytest.raises(SemlocError):
        md.require("map")
    assert md.begin_part("map", "h", "other") is False               # other data
    assert md.begin_part("map", "other", "other") is False           # other config
    assert md.begin_part("map", "other", "other") is True
    md.begin_part("retrieval", "r")
    assert md.begin_part("retrieval", "r") is True                    # no data digest recorded either time


def test_staged_results_live_until_the_part_finishes_or_is_reset(tmp_path):
    md = MapDir(tmp_path)
    md.begin_part("features/sift", "h")
    md.staging("features/sift").put("db/1.png", keypoints=np.zeros((1, 2)))
    assert (tmp_path / "staging" / "features" / "sift" / "db|1.png.npz").is_file()
    md.begin_part("features/sift", "h")                               # a resumed run keeps them
    assert md.staging("features/sift").has("db/1.png")
    md.finish_part("features/sift")
    assert not (tmp_path / "staging" / "features" / "sift").exists()
    md.begin_part("map", "h")
    md.staging("map/depth").put("db/1.png", depth=np.zeros((2, 2)))  # store_depths' staging belongs to map
    md.reset_part("map")
    assert "map" not in _disk(tmp_path)["parts"] and not (tmp_path / "staging" / "map").exists()
    assert "features/sift" in _disk(tmp_path)["parts"]
    md.reset_part("never-built")                                      # nothing to forget: fine


# -- adopting a part from another map ---------------------------------------------------------------

def _features_file(path: Path, groups: dict[str, float]) -> None:
    with h5py.File(path / "features.h5", "a") as f:
        for kind, value in groups.items():
            f[f"{kind}/db|1.png/descriptors"] = np.full((2, 4), value)


def test_adopting_a_feature_part_copies_only_its_group(tmp_path):
    other, mine = MapDir(tmp_path / "other"), MapDir(tmp_path / "mine")
    _features_file(other.path, {"sift": 1.0, "disk": 2.0})
    other.begin_part("features/sift", "hs", "d")
    other.finish_part("features/sift", {"seconds": 4.0})
    _features_file(mine.path, {"sift": -1.0, "superpoint": 3.0})
    mine.begin_part("features/sift", "old-hash", "d")
    mine.finish_part("features/sift")
    assert mine.adopt_part(other, "features/sift") is True
    with h5py.File(mine.path / "features.h5", "r") as f:
        assert sorted(f) == ["sift", "superpoint"]                   # not the other map's disk group
        assert f["sift/db|1.png/descriptors"][()].tolist() == [[1.0] * 4] * 2
        assert f["superpoint/db|1.png/descriptors"][()].tolist() == [[3.0] * 4] * 2
    assert _disk(mine.path)["parts"]["features/sift"] == {"hash": "hs", "data": "d", "done": True, "seconds": 4.0}
    assert sorted(p.name for p in mine.path.iterdir()) == ["features.h5", "map.json"]   # no temporary file left
    assert mine.adopt_part(other, "features/sift") is False          # already the same part


def test_adopting_a_file_part_copies_its_files_byte_for_byte(tmp_path):
    other, mine = MapDir(tmp_path / "other"), MapDir(tmp_path / "mine")
    with h5py.File(other.path / "semantics.h5", "w") as f:
        f["db|1.png"] = np.arange(6, dtype=np.uint8)
    np.savez(other.path / "retrieval.npz", descriptors=np.eye(2))
    (mine.path / "semantics.h5").write_bytes(b"mine, stale")
    for part in ("semantics", "retrieval"):
        other.begin_part(part, f"h-{part}", "d")
        other.finish_part(part)
        assert mine.adopt_part(other, part) is True
    for name in ("semantics.h5", "retrieval.npz"):
        assert (mine.path / name).read_bytes() == (other.path / name).read_bytes(), name
    assert _disk(mine.path)["parts"] == _disk(other.path)["parts"]
    assert not list(mine.path.glob("*.adopt"))


def test_adopting_the_map_part_copies_its_folders(tmp_path):
    other, mine = MapDir(tmp_path / "other"), MapDir(tmp_path / "mine")
    for name in ("depth.h5", "visibility.h5"):
        with h5py.File(other.path / name, "w") as f:
            f["x"] = np.arange(2)
    write_points_ply(other.path / "points.ply", _points())
    (other.path / "mvs_raw").mkdir()
    (other.path / "mvs_raw" / "a.npz").write_bytes(b"theirs")
    (other.path / "sfm" / "0").mkdir(parents=True)
    (other.path / "sfm" / "0" / "points3D.bin").write_bytes(b"model")
    (mine.path / "mvs_raw").mkdir()
    (mine.path / "mvs_raw" / "stale.npz").write_bytes(b"mine")
    other.begin_part("map", "hm", "d")
    other.finish_part("map", {"builder": "mvs", "parts": ["depth", "points", "visibility"]})
    assert mine.adopt_part(other, "map") is True
    assert sorted(p.name for p in (mine.path / "mvs_raw").iterdir()) == ["a.npz"]          # theirs replaces mine
    assert (mine.path / "sfm" / "0" / "points3D.bin").read_bytes() == b"model"
    assert (mine.path / "points.ply").read_bytes() == (other.path / "points.ply").read_bytes()
    assert mine.part_done("map", "hm", "d")


def test_nothing_is_adopted_from_an_unfinished_or_absent_part_or_onto_the_same_part(tmp_path):
    other, mine = MapDir(tmp_path / "other"), MapDir(tmp_path / "mine")
    (other.path / "semantics.h5").write_bytes(b"theirs")
    (mine.path / "semantics.h5").write_bytes(b"mine")
    assert mine.adopt_part(other, "semantics") is False                # the other map has no such part
    other.begin_part("semantics", "h", "d")
    assert mine.adopt_part(other, "semantics") is False                # not finished there
    other.finish_part("semantics")
    mine.begin_part("semantics", "h", "d")
    mine.finish_part("semantics")
    assert mine.adopt_part(other, "semantics") is False                # the same part is here already
    assert (mine.path / "semantics.h5").read_bytes() == b"mine"
    mine.begin_part("semantics", "h", "other data")
    mine.finish_part("semantics")
    assert mine.adopt_part(other, "semantics") is True                 # the same config on other data: replaced
    assert (mine.path / "semantics.h5").read_bytes() == b"theirs" and mine.part_done("semantics", "h", "d")


# -- the lock --------------------------------------------------------------------------------------

def test_the_lock_file_names_the_writer_while_it_holds_the_lock_and_is_emptied_after(tmp_path, monkeypatch):
    held: set[int] = set()
    monkeypatch.setattr(lock_module, "HELD", held)
    md = MapDir(tmp_path)
    with md.lock():
        text = (tmp_path / ".lock").read_text()
        m = re.fullmatch(r"semloc pid (\d+) on (\S+) since \d{4}-\d\d-\d\d \d\d:\d\d:\d\d\n", text)
        assert m and int(m[1]) == os.getpid() and m[2] == socket.gethostname(), text
        assert len(held) == 1
        with pytest.raises(SemlocError) as exc:
            MapDir(tmp_path).lock().__enter__()
        assert str(exc.value) == f"{tmp_path} is being built by {text.strip()}; wait until it finishes, or build into another map_dir"
    assert (tmp_path / ".lock").read_text() == "" and held == set()
    with pytest.raises(RuntimeError):
        with md.lock():
            raise RuntimeError("the build failed")
    assert (tmp_path / ".lock").read_text() == "" and held == set()
    with md.lock():                                                    # released however the block ended
        pass


def test_taking_the_lock_reads_map_json_again(tmp_path):
    md = MapDir(tmp_path)
    MapDir(tmp_path).begin_part("map", "written by the previous build")
    assert "map" not in md.meta["parts"]
    with md.lock():
        assert md.meta["parts"]["map"]["hash"] == "written by the previous build"


def test_readers_share_and_release_the_lock(tmp_path):
    a, b = MapDir(tmp_path), MapDir(tmp_path)
    with a.reading(), b.reading():
        with pytest.raises(SemlocError, match="is being read by a semloc localize or compare; wait until it finishes"):
            a.lock().__enter__()
    with a.lock():
        with pytest.raises(SemlocError, match="; localize once it has finished"):
            b.reading().__enter__()
    with b.reading():
        pass


def test_a_map_whose_lock_file_cannot_be_opened_is_read_without_a_lock(tmp_path):
    """(a map on a read-only disk: nobody can be building it)"""
    (tmp_path / ".lock").mkdir()                 # open(".lock", "a+") fails with an OSError
    entered = False
    with MapDir(tmp_path).reading():
        entered = True
    assert entered


# -- repair ----------------------------------------------------------------------------------------

def test_an_intact_map_has_nothing_to_repair(tmp_path):
    md = _built_map(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert md.drop_damaged() == []
    assert _done(md) == ALL_PARTS
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before


def test_a_damaged_features_file_is_removed_and_every_feature_part_forgotten(tmp_path):
    md = _built_map(tmp_path)
    (tmp_path / "features.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(100))
    found = md.drop_damaged()
    assert len(found) == 1 and found[0].startswith(f"{tmp_path / 'features.h5'}: ")
    assert not (tmp_path / "features.h5").exists()
    assert _done(md) == ["map", "retrieval", "semantics"]
    assert sorted(_disk(tmp_path)["parts"]) == ["map", "retrieval", "semantics"]


def test_a_missing_feature_group_forgets_only_its_part(tmp_path):
    md = _built_map(tmp_path)
    with h5py.File(tmp_path / "features.h5", "a") as f:
        del f["disk"]
    assert md.drop_damaged() == [f"{tmp_path / 'features.h5'} has no group for part 'features/disk': it is rebuilt"]
    assert (tmp_path / "features.h5").exists() and _done(md) == ["features/sift", "map", "retrieval", "semantics"]


@pytest.mark.parametrize("name, part, error", [
    ("points.ply", "map", "SemlocError"),              # size disagrees with the header
    ("depth.h5", "map", "OSError"),
    ("retrieval.npz", "retrieval", "BadZipFile"),
    ("semantics.h5", "semantics", "OSError"),
])
def test_a_truncated_part_file_is_removed_and_its_part_forgotten(tmp_path, name, part, error):
    md = _built_map(tmp_path)
    path = tmp_path / name
    path.write_bytes(path.read_bytes()[: path.stat().st_size - 7])
    found = md.drop_damaged()
    assert len(found) == 1 and found[0].startswith(f"{path}: {error}"), found
    assert not path.exists()
    assert _done(md) == sorted(set(ALL_PARTS) - {part})
    files = {"features.h5", "semantics.h5", "depth.h5", "visibility.h5", "points.ply", "retrieval.npz", "map.json"}
    assert {p.name for p in tmp_path.iterdir() if p.is_file()} == files - {name}        # only the damaged file removed


def test_a_missing_file_forgets_a_finished_part_but_not_one_still_being_built(tmp_path):
    md = _built_map(tmp_path)
    (tmp_path / "semantics.h5").unlink()
    assert md.drop_damaged() == [f"{tmp_path / 'semantics.h5'} is missing: part 'semantics' is rebuilt"]
    assert "semantics" not in _disk(tmp_path)["parts"]
    md.begin_part("semantics", "h")                   # being built: its file is not written yet
    assert md.drop_damaged() == [] and "semantics" in _disk(tmp_path)["parts"]


def test_a_damaged_file_of_an_unfinished_part_is_removed_too(tmp_path):
    md = _built_map(tmp_path)
    md.begin_part("semantics", "h2")                 # rebuilding, its old file damaged meanwhile
    (tmp_path / "semantics.h5").write_bytes(b"junk")
    found = md.drop_damaged()
    assert len(found) == 1 and "semantics.h5" in found[0]
    assert not (tmp_path / "semantics.h5").exists() and "semantics" not in _disk(tmp_path)["parts"]


def test_staged_leftovers_of_finished_parts_are_removed_and_those_of_unfinished_parts_kept(tmp_path):
    md = _built_map(tmp_path)
    md.begin_part("retrieval", "h2")                  # being rebuilt
    for part in ("features/sift", "map/depth", "semantics", "retrieval"):
        md.staging(part).put("db/1.png", a=np.zeros(1))
    assert md.drop_damaged() == []
    left = sorted(p.relative_to(tmp_path / "staging").as_posix() for p in (tmp_path / "staging").rglob("*.npz"))
    assert left == ["retrieval/db|1.png.npz"]
    assert _done(md) == ["features/disk", "features/sift", "map", "semantics"]


def test_h5_names_a_missing_or_damaged_file(tmp_path):
    md = MapDir(tmp_path)
    with pytest.raises(SemlocError) as exc:
        with md.h5("depth.h5"):
            pass
    assert str(exc.value).startswith(f"{tmp_path / 'depth.h5'} is missing; rerun `semloc build-map` with map_dir={tmp_path}")
    (tmp_path / "depth.h5").write_bytes(b"not hdf5")
    with pytest.raises(SemlocError, match=r"depth\.h5 is damaged or truncated .*semloc build-map"):
        with md.h5("depth.h5"):
            pass
    with md.h5("new.h5", "w") as f:
        f["x"] = np.arange(2)
    with h5py.File(tmp_path / "new.h5", "r") as f:
        assert f["x"][()].tolist() == [0, 1]


def test_config_hash_is_stable_under_key_order_and_the_same_for_a_config_node():
    from omegaconf import OmegaConf

    a = config_hash({"x": 1, "y": {"a": [1, 2], "b": "s"}})
    assert a == config_hash({"y": {"b": "s", "a": [1, 2]}, "x": 1})
    assert a == config_hash(OmegaConf.create({"x": 1, "y": {"a": [1, 2], "b": "s"}}))
    assert a == config_hash(OmegaConf.create({"x": "${y.a[0]}", "y": {"a": [1, 2], "b": "s"}}))   # resolved first
    assert a != config_hash({"x": 2, "y": {"a": [1, 2], "b": "s"}}) and a != config_hash({"x": 1, "y": {"a": [2, 1], "b": "s"}})
    assert re.fullmatch(r"[0-9a-f]{16}", a)
