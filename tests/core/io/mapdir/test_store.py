"""The HDF5 stores of a map (checksummed arrays and features), the per-image staging store (ImageStore) and
the packing of a finished part. The files are read back with h5py and numpy directly, not with the code."""
from __future__ import annotations

import zipfile
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from semloc.core.errors import SemlocError
from semloc.core.io.mapdir import (
    ImageStore,
    MapDir,
    SemanticPoints,
    h5_key,
    pack_arrays,
    pack_features,
    read_points_ply,
    store,
    store_depths,
    write_semantic_points,
)
from semloc.core.types import LocalFeatures


def _flip(path, dataset: str, at: int = 8, n: int = 8) -> None:
    """Invert `n` bytes of the stored data of `dataset` (its first chunk) in place."""
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        offset = ds.id.get_offset() if ds.chunks is None else ds.id.get_chunk_info(0).byte_offset
    raw = bytearray(path.read_bytes())
    raw[offset + at: offset + at + n] = bytes(255 - b for b in raw[offset + at: offset + at + n])
    path.write_bytes(bytes(raw))


def _feats(n: int, dim: int = 8, seed: int = 0, size=(640, 480)) -> LocalFeatures:
    rng = np.random.default_rng(seed)
    return LocalFeatures("sift", rng.uniform(0, 400, (n, 2)), rng.uniform(0, 1, n), rng.normal(size=(n, dim)), size)


def test_h5_key_keeps_names_flat():
    assert h5_key("db/sub/0001.png") == "db|sub|0001.png"
    assert h5_key("plain.jpg") == "plain.jpg"


def test_put_array_stores_one_flat_checksummed_compressed_dataset_per_name(tmp_path):
    arr = np.arange(12, dtype=np.float32).reshape(3, 4)
    with h5py.File(tmp_path / "a.h5", "w") as f:
        store.put_array(f, "grp", "db/x.png", arr)
        store.put_array(f, "", "db/y.png", arr[:1], compress=False)
    with h5py.File(tmp_path / "a.h5", "r") as f:
        assert list(f["grp"]) == ["db|x.png"]                      # no nested db/ group
        ds = f["grp/db|x.png"]
        assert np.array_equal(ds[()], arr) and ds.dtype == np.float32
        assert ds.fletcher32 and ds.compression == "gzip" and ds.compression_opts == 1
        plain = f["db|y.png"]
        assert plain.fletcher32 and plain.compression is None and np.array_equal(plain[()], arr[:1])
        assert store.has(f, "grp", "db/x.png") and store.has(f, "", "db/y.png")
        assert not store.has(f, "", "db/x.png") and not store.has(f, "grp", "db/y.png")


def test_put_array_replaces_an_entry_and_get_array_reads_it(tmp_path):
    with h5py.File(tmp_path / "a.h5", "w") as f:
        store.put_array(f, "", "x", np.zeros((5, 5)))
        store.put_array(f, "", "x", np.array([1, 2, 3], np.int32))
        got = store.get_array(f, "", "x")
    assert got.tolist() == [1, 2, 3] and got.dtype == np.int32


def test_an_empty_array_is_stored_without_a_checksum_and_reads_back_empty(tmp_path):
    """HDF5 cannot checksum an empty dataset: it is stored without one rather than refused."""
    with h5py.File(tmp_path / "a.h5", "w") as f:
        store.put_array(f, "", "none", np.zeros((0, 3), np.float16))
        assert not f["none"].fletcher32
        got = store.get_array(f, "", "none")
    assert got.shape == (0, 3) and got.dtype == np.float16


def test_a_missing_entry_is_an_error_naming_the_file_and_the_image(tmp_path):
    with h5py.File(tmp_path / "depth.h5", "w") as f:
        with pytest.raises(SemlocError, match=r"depth\.h5 has no entry for 'db/1\.png'; rebuild the map"):
            store.get_array(f, "", "db/1.png")
        with pytest.raises(SemlocError, match=r"depth\.h5 has no sift features of 'db/1\.png'"):
            store.get_features(f, "sift", "db/1.png")


def test_damaged_bytes_of_an_uncompressed_array_are_an_error_not_data(tmp_path):
    """compress=False still chunks the dataset for its fletcher32 checksum: flipped bytes are caught."""
    path = tmp_path / "a.h5"
    with h5py.File(path, "w") as f:
        store.put_array(f, "", "db/1.png", np.arange(1000, dtype=np.float32), compress=False)
    _flip(path, "db|1.png", at=400)
    with h5py.File(path, "r") as f:
        with pytest.raises(SemlocError, match=r"a\.h5: the entry of 'db/1\.png' is damaged .*semloc build-map"):
            store.get_array(f, "", "db/1.png")


def test_features_read_back_with_half_precision_descriptors_and_the_image_size(tmp_path):
    feats = _feats(50)
    with h5py.File(tmp_path / "features.h5", "w") as f:
        store.put_features(f, "sift", "db/1.png", feats)
        store.put_features(f, "sift", "db/2.png", _feats(3, size=None), half=False)
    with h5py.File(tmp_path / "features.h5", "r") as f:
        g = f["sift/db|1.png"]
        assert g["descriptors"].dtype == np.float16 and g.attrs["image_size"].tolist() == [640, 480]
        assert all(g[k].fletcher32 for k in ("keypoints", "scores", "descriptors"))
        got = store.get_features(f, "sift", "db/1.png")
        full = store.get_features(f, "sift", "db/2.png")
    assert got.kind == "sift" and got.image_size == (640, 480)
    assert np.array_equal(got.keypoints, feats.keypoints) and np.array_equal(got.scores, feats.scores)
    assert got.descriptors.dtype == np.float32
    assert np.array_equal(got.descriptors, feats.descriptors.astype(np.float16).astype(np.float32))   # float16 rounding
    assert full.image_size is None and np.array_equal(full.descriptors, _feats(3).descriptors)       # half=False: exact


def test_features_without_their_complete_mark_are_not_there(tmp_path):
    """A group whose write was interrupted (the `complete` attribute is written last) is redone on resume."""
    with h5py.File(tmp_path / "features.h5", "w") as f:
        g = f.create_group("sift/db|1.png")
        g["keypoints"], g["scores"], g["descriptors"] = np.zeros((2, 2)), np.zeros(2), np.zeros((2, 4))
        assert not store.has_features(f, "sift", "db/1.png")
        assert not store.has_features(f, "sift", "db/2.png")
        store.put_feature_arrays(f, "sift", "db/1.png", np.ones((1, 2), np.float32), np.ones(1, np.float32), np.ones((1, 4)))
        assert store.has_features(f, "sift", "db/1.png")
        assert list(f["sift/db|1.png"]) == ["descriptors", "keypoints", "scores"]
        assert store.get_features(f, "sift", "db/1.png").keypoints.tolist() == [[1.0, 1.0]]


def test_an_image_without_features_is_stored_and_read_back_empty(tmp_path):
    with h5py.File(tmp_path / "features.h5", "w") as f:
        store.put_features(f, "sift", "blank", _feats(0, dim=16))
        assert store.has_features(f, "sift", "blank")
        got = store.get_features(f, "sift", "blank")
    assert got.keypoints.shape == (0, 2) and got.scores.shape == (0,) and got.descriptors.shape == (0, 16)


def test_damaged_feature_data_is_an_error_naming_the_image(tmp_path):
    path = tmp_path / "features.h5"
    with h5py.File(path, "w") as f:
        store.put_features(f, "sift", "db/1.png", _feats(200, dim=32))
    _flip(path, "sift/db|1.png/descriptors", at=100)
    with h5py.File(path, "r") as f:
        with pytest.raises(SemlocError, match=r"features\.h5: the entry of 'db/1\.png' is damaged"):
            store.get_features(f, "sift", "db/1.png")


# -- ImageStore ------------------------------------------------------------------------------------

def test_image_store_put_has_get_clear(tmp_path):
    st = ImageStore(tmp_path / "staging" / "features" / "sift")
    assert not st.has("db/1.png")
    arrays = {"keypoints": np.arange(6, dtype=np.float32).reshape(3, 2), "mask": np.array([True, False]),
              "depth": np.full((2, 2), 1.5, np.float16)}
    st.put("db/1.png", **arrays)
    assert st.has("db/1.png") and not st.has("db/2.png")
    assert sorted(p.name for p in st.root.iterdir()) == ["db|1.png.npz"]          # flat, no temporary left
    with np.load(st.root / "db|1.png.npz") as z:                                   # an ordinary npz
        assert sorted(z.files) == sorted(arrays)
    got = st.get("db/1.png")
    assert sorted(got) == sorted(arrays)
    for k, v in arrays.items():
        assert got[k].dtype == v.dtype and np.array_equal(got[k], v), k
    st.clear()
    assert not st.root.exists() and not st.has("db/1.png")
    st.clear()                                                                    # nothing to clear: fine


def test_image_store_put_replaces_the_whole_entry(tmp_path):
    st = ImageStore(tmp_path)
    st.put("a", x=np.zeros(3), y=np.ones(2))
    st.put("a", x=np.arange(4))
    got = st.get("a")
    assert list(got) == ["x"] and got["x"].tolist() == [0, 1, 2, 3]


def test_image_store_a_missing_entry_is_an_error_naming_its_file(tmp_path):
    st = ImageStore(tmp_path / "s")
    with pytest.raises(SemlocError) as exc:
        st.get("db/1.png")
    assert str(exc.value) == f"{tmp_path / 's' / 'db|1.png.npz'} is missing; rebuild the map"


@pytest.mark.parametrize("damage", ["overwritten", "truncated", "empty"])
def test_image_store_a_damaged_file_is_an_error_naming_it(tmp_path, damage):
    st = ImageStore(tmp_path)
    st.put("db/1.png", depth=np.arange(2000, dtype=np.float64))
    path = tmp_path / "db|1.png.npz"
    raw = bytearray(path.read_bytes())
    if damage == "overwritten":               # the middle of the array's bytes: the zip's CRC-32 disagrees
        raw[len(raw) // 2: len(raw) // 2 + 16] = b"\xaa" * 16
    elif damage == "truncated":
        raw = raw[: len(raw) // 2]
    else:
        raw = b""
    path.write_bytes(bytes(raw))
    if damage == "overwritten":
        with zipfile.ZipFile(path) as z:
            assert z.testzip() == "depth.npy"    # the reference: zipfile's own CRC check names the member
    with pytest.raises(SemlocError) as exc:
        st.get("db/1.png")
    assert str(path) in str(exc.value) and "is damaged" in str(exc.value) and "semloc build-map" in str(exc.value)


@pytest.mark.xfail(strict=True, reason="h5_key maps '/' to '|' (its comment says 'readable but unambiguous'), so the image "
                   "names 'a/b.png' and 'a|b.png' share one entry: the second put silently replaces the first")
def test_two_different_image_names_have_two_entries(tmp_path):
    st = ImageStore(tmp_path)
    st.put("a/b.png", v=np.array([1]))
    st.put("a|b.png", v=np.array([2]))
    assert st.get("a/b.png")["v"].tolist() == [1] and st.get("a|b.png")["v"].tolist() == [2]


# -- writing and packing a part's files -------------------------------------------------------------

def test_atomic_h5_leaves_the_old_file_when_filling_fails(tmp_path):
    path = tmp_path / "semantics.h5"
    with h5py.File(path, "w") as f:
        f["a"] = np.arange(3)
    before = path.read_bytes()

    def fill(f):
        f["b"] = np.arange(4)
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError, match="killed"):
        store.atomic_h5(path, fill, keep_from=path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["semantics.h5"]
    store.atomic_h5(path, lambda f: f.create_dataset("b", data=np.arange(4)), keep_from=path)
    with h5py.File(path, "r") as f:
        assert sorted(f) == ["a", "b"] and f["a"][()].tolist() == [0, 1, 2]
    store.atomic_h5(path, lambda f: f.create_dataset("c", data=np.arange(1)))           # no keep_from: a new file
    with h5py.File(path, "r") as f:
        assert sorted(f) == ["c"]


def test_pack_arrays_writes_one_dataset_per_listed_image(tmp_path):
    md = MapDir(tmp_path / "map")
    st = md.staging("semantics")
    labels = {f"db/{i}.png": np.full((2, 3), i, np.uint8) for i in range(3)}
    for name, lab in labels.items():
        st.put(name, labels=lab, other=np.zeros(1))
    pack_arrays(md, "semantics.h5", ["db/0.png", "db/2.png"], st, "labels", compress=False)
    with h5py.File(md.path / "semantics.h5", "r") as f:
        assert sorted(f) == ["db|0.png", "db|2.png"]
        assert np.array_equal(f["db|2.png"][()], labels["db/2.png"]) and f["db|2.png"].dtype == np.uint8
        assert f["db|0.png"].compression is None and f["db|0.png"].fletcher32
    assert not (md.path / "semantics.h5.tmp").exists()


def test_pack_features_replaces_its_kind_and_keeps_the_other_kinds(tmp_path):
    md = MapDir(tmp_path / "map")
    sift = {"a": _feats(4, seed=1), "b": _feats(5, seed=2)}
    with h5py.File(md.path / "features.h5", "w") as f:
        for name, feats in sift.items():
            store.put_features(f, "sift", name, feats, half=False)
        store.put_features(f, "disk", "stale", _feats(2, seed=3))         # an earlier build's disk features
    st = md.staging("features/disk")
    kp, sc, de = np.ones((3, 2), np.float32), np.full(3, 0.5, np.float32), np.full((3, 4), 0.25, np.float16)
    st.put("a", keypoints=kp, scores=sc, descriptors=de, image_size=np.array([320, 240]))
    st.put("c", keypoints=kp[:1], scores=sc[:1], descriptors=de[:1])
    pack_features(md, "disk", ["a", "c"], st)
    with h5py.File(md.path / "features.h5", "r") as f:
        assert sorted(f) == ["disk", "sift"] and sorted(f["disk"]) == ["a", "c"]       # the stale image is gone
        for name, feats in sift.items():
            assert np.array_equal(f[f"sift/{name}/descriptors"][()], feats.descriptors), name
            assert f[f"sift/{name}"].attrs["complete"]
        assert np.array_equal(f["disk/a/descriptors"][()], de) and f["disk/a"].attrs["image_size"].tolist() == [320, 240]
        assert "image_size" not in f["disk/c"].attrs and f["disk/c"].attrs["complete"]
    assert sorted(p.name for p in md.path.iterdir()) == ["features.h5", "staging"]


def test_write_semantic_points_groups_the_observations_by_image(tmp_path):
    md = MapDir(tmp_path / "map")
    rng = np.random.default_rng(0)
    n = 6

    def f32(*shape):
        return rng.normal(size=shape).astype(np.float32).astype(np.float64)

    pts = SemanticPoints(f32(n, 3), np.arange(n, dtype=np.uint8), f32(n), f32(n), f32(n, 3), f32(n), np.arange(n) + 1,
                         f32(n, 3), f32(n))
    names = ["db/1.png", "db/2.png", "db/3.png", "db/4.png"]
    obs_img = np.array([2, 0, 2, 0, 1, 2])
    obs_pt = np.array([5, 3, 1, 4, 0, 2])
    with h5py.File(md.path / "visibility.h5", "w") as f:           # an earlier build's file, with another image
        f["old"] = np.arange(3)
    write_semantic_points(md, pts, obs_pt, obs_img, names)
    with h5py.File(md.path / "visibility.h5", "r") as f:
        assert sorted(f) == ["db|1.png", "db|2.png", "db|3.png", "db|4.png"]
        got = {k: f[k][()] for k in f}
    # by hand: image 0 sees points 3, 4; image 1 sees 0; image 2 sees 5, 1, 2 (in observation order); image 3 none
    assert got["db|1.png"].tolist() == [3, 4] and got["db|2.png"].tolist() == [0] and got["db|3.png"].tolist() == [5, 1, 2]
    assert got["db|4.png"].shape == (0,)
    assert all(v.dtype == np.int32 for v in got.values())
    assert np.array_equal(read_points_ply(md.path / "points.ply").xyz, pts.xyz)
    assert sorted(p.name for p in md.path.iterdir()) == ["points.ply", "visibility.h5"]


def test_store_depths_stages_each_image_and_resumes_without_reloading(tmp_path):
    md = MapDir(tmp_path / "map")
    records = [SimpleNamespace(name=f"db/{i}.png") for i in range(3)]
    md.staging("map/depth").put("db/1.png", depth=np.full((2, 2), 7, np.float16))   # staged by a killed run
    loaded = []

    def load(rec):
        loaded.append(rec.name)
        return np.full((2, 2), 1 / 3 + int(rec.name[3]), np.float32)

    store_depths(md, records, load, "float16")
    assert loaded == ["db/0.png", "db/2.png"]
    with h5py.File(md.path / "depth.h5", "r") as f:
        assert sorted(f) == ["db|0.png", "db|1.png", "db|2.png"]
        assert all(f[k].dtype == np.float16 for k in f)
        assert f["db|0.png"][()].tolist() == [[np.float16(np.float32(1 / 3))] * 2] * 2
        assert f["db|1.png"][()].tolist() == [[7.0] * 2] * 2                    # the staged one, not reloaded
        assert f["db|2.png"][()].tolist() == [[np.float16(np.float32(2 + 1 / 3))] * 2] * 2
    assert sorted(p.name for p in (md.path / "staging" / "map" / "depth").iterdir()) == ["db|0.png.npz", "db|1.png.npz",
                                                                                        "db|2.png.npz"]
