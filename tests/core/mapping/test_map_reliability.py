"""A map knows the data it was built from, one writer at a time, and damaged map files are errors that
name the file (localize) or are rebuilt (build-map) — never a traceback, never a silent wrong result."""
from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest

import semloc
from semloc import pipeline
from semloc.cli import main
from semloc.core.errors import SemlocError
from semloc.core.io.dataset import Dataset
from semloc.core.io.mapdir import MapDir, SemanticPoints, write_points_ply
from semloc.core.mapping import fingerprint
from tests.conftest import map_arrays


@pytest.fixture
def copied(tiny_map, tiny_world, tmp_path):
    """(world, map_dir, cfg, comps): copies of the tiny world (file times kept) and of its built map."""
    cfg, comps = tiny_map
    world, map_dir = tmp_path / "world", tmp_path / "map"
    shutil.copytree(tiny_world, world)
    shutil.copytree(cfg.map_dir, map_dir)
    cfg = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={map_dir}", f"out={tmp_path / 'res'}",
                                      "map=depth", "segmentation=label_files"])
    return world, map_dir, cfg, comps


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_a_map_refuses_other_data_and_build_map_rebuilds_what_it_read(copied, capsys):
    world, map_dir, cfg, comps = copied
    args = ["localize", f"dataset.path={world}", f"map_dir={map_dir}", f"out={map_dir.parent / 'res'}"]
    first = Dataset.open(world).database[0].name
    pipeline.Localizer(cfg, comps)                   # the same content in another folder: the same map
    path = world / "images" / first
    os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))
    pipeline.Localizer(cfg, comps)                   # touched, content unchanged: still the same map
    img = cv2.imread(str(path))
    cv2.imwrite(str(path), 255 - img)                # the same name, another image
    err = _one_line_error(capsys, args)
    assert "map part 'features/rootsift'" in err and "built from other data" in err
    assert f"1 image file(s) changed (e.g. {first})" in err and "semloc build-map" in err
    pipeline.build_map(cfg, comps)
    md = MapDir.open_existing(map_dir)
    with md.h5("features.h5") as f:
        stored = MapDir.get_features(f, "rootsift", first)
    fresh = comps.features["rootsift"].extract(Dataset.open(world).image(first))
    assert np.array_equal(stored.keypoints, fresh.keypoints)        # the new image's features, not the old
    pipeline.Localizer(cfg, comps)


def test_which_parts_each_input_invalidates():
    """By hand: an image file change reaches every part; a pose, camera, depth file or the SfM model only
    the dense map; a label file the segmentation and the map."""
    e = {"image": {"sha1": "a"}, "depth": {"sha1": "d"}, "semantics": {"sha1": "s"}, "camera": ["PINHOLE", 4, 3, 1.0],
         "pose": [1.0, 0, 0, 0, 0, 0, 0]}
    fp = {"version": fingerprint.VERSION, "images": {"db/1.png": e, "db/2.png": copy.deepcopy(e)},
          "sparse": {"points3D.bin": {"sha1": "p"}}}
    parts = ("features/sift", "retrieval", "semantics", "map")

    def changed(mutate):
        fp2 = copy.deepcopy(fp)
        mutate(fp2)
        return {p for p in parts if fingerprint.digest(fp, p) != fingerprint.digest(fp2, p)}

    assert changed(lambda f: f["images"]["db/2.png"]["image"].update(sha1="b")) == set(parts)
    assert changed(lambda f: f["images"]["db/2.png"]["pose"].__setitem__(4, 0.5)) == {"map"}
    assert changed(lambda f: f["images"]["db/2.png"]["camera"].__setitem__(3, 2.0)) == {"map"}
    assert changed(lambda f: f["images"]["db/1.png"]["depth"].update(sha1="x")) == {"map"}
    assert changed(lambda f: f["sparse"]["points3D.bin"].update(sha1="q")) == {"map"}
    assert changed(lambda f: f["images"]["db/1.png"]["semantics"].update(sha1="x")) == {"semantics", "map"}
    assert changed(lambda f: f["images"]["db/1.png"]["image"].update(mtime_ns=5)) == set()   # content counts
    assert changed(lambda f: f["images"].pop("db/2.png")) == set(parts)
    fp2 = copy.deepcopy(fp)
    fp2["images"]["db/2.png"]["pose"][4] = 0.5
    fp2["images"]["db/3.png"] = e
    assert fingerprint.explain(fp, fp2, "map") == ("1 database image(s) not in the map (e.g. db/3.png); "
                                                   "1 pose(s) changed (e.g. db/2.png)")
    assert "no fingerprint" in fingerprint.explain(None, fp2, "map")


def _holder(map_dir, how: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom semloc.core.io.mapdir import MapDir\n"
                             f"with MapDir(sys.argv[1]).{how}():\n    print('locked', flush=True)\n    time.sleep(120)",
                             str(map_dir)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_one_writer_at_a_time_and_a_killed_writer_leaves_no_lock(copied, capsys):
    world, map_dir, cfg, comps = copied
    holder = _holder(map_dir, "lock")
    try:
        err = _one_line_error(capsys, ["build-map", f"dataset.path={world}", f"map_dir={map_dir}"])
        assert f"is being built by semloc pid {holder.pid}" in err and "another map_dir" in err
        # and no localize while it writes: a query would mix the files of two builds
        err = _one_line_error(capsys, ["localize", f"dataset.path={world}", f"map_dir={map_dir}", f"out={map_dir.parent / 'r'}"])
        assert f"is being built by semloc pid {holder.pid}" in err and "localize once it has finished" in err
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    pipeline.build_map(cfg, comps)             # SIGKILLed holder: the kernel released its lock


def test_readers_share_the_map_and_a_build_waits_for_them(copied, capsys):
    world, map_dir, cfg, comps = copied
    pipeline.build_map(cfg, comps)             # a writer that finished leaves the map to its readers
    cfg.localize.max_queries = 2
    reader = _holder(map_dir, "reading")
    try:
        loc = pipeline.Localizer(cfg, comps)   # readers do not block each other
        assert loc.run({"r": False})["r"]
        capsys.readouterr()
        err = _one_line_error(capsys, ["build-map", f"dataset.path={world}", f"map_dir={map_dir}"])
        assert "is being read by a semloc localize or compare" in err and "wait until it finishes" in err
    finally:
        reader.kill()
        reader.wait()
        reader.stdout.close()
    md = MapDir(map_dir)                       # a map rebuilt between opening and running: an error, not a mix
    with md.lock():
        md.meta["parts"]["map"]["seconds"] = -1.0
        md._save()
    with pytest.raises(SemlocError, match="was rebuilt since this localizer opened it"):
        loc.run({"r": False})
    pipeline.Localizer(cfg, comps).run({"r": False})


def test_staged_results_of_a_finished_part_are_dropped_on_the_next_build(copied):
    """Killed after map.json says a part is done but before its staging folder was removed: the next
    build removes the leftovers and changes nothing else."""
    world, map_dir, cfg, comps = copied
    before = map_arrays(map_dir)
    for folder in ("features/rootsift", "semantics", "map/depth"):
        (map_dir / "staging" / folder).mkdir(parents=True)
        np.savez(map_dir / "staging" / folder / "x.npz", a=np.zeros(3))
    pipeline.build_map(cfg, comps)
    assert not (map_dir / "staging").exists()
    after = map_arrays(map_dir)
    assert sorted(after) == sorted(before) and all(np.array_equal(before[k], after[k]) for k in before)


def test_weight_files_are_part_of_the_config_hash(tmp_path):
    """Retrained weights under the same file name are another map; the same file moved is the same map."""
    import semloc.core.mapping.parts as C

    shipped = Path(semloc.__file__).parent / "models" / "synth_night.pt"

    def sem_hash(weights) -> str:
        cfg = semloc.compose("build-map", ["dataset.path=/nowhere", "map_dir=/nowhere", "segmentation=synth",
                                           f"segmentation.weights={weights}"])
        return C.part_hashes(cfg)["semantics"]

    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    shutil.copyfile(shipped, a)
    shutil.copyfile(shipped, b)
    assert sem_hash("semloc:synth_night") == sem_hash(a) == sem_hash(b)
    with open(b, "ab") as fh:                  # "retrained": same name, other content
        fh.write(b"\0")
    assert sem_hash(b) != sem_hash(a)
    assert sem_hash(tmp_path / "none.pt") != sem_hash(a)     # a missing file hashes by its name (the loader names it)


def test_colmap_depth_files_are_fingerprinted_where_they_are_read(copied):
    """map.depth_source=colmap reads depth from a COLMAP workspace outside the dataset: changing one of
    those files makes the map stale, as a changed DATASET/depth file does."""
    from semloc.core.io import colmap_model

    world, map_dir, _, _ = copied
    ws = map_dir.parent / "ws"
    names = [r.name for r in Dataset.open(world).database]
    for name in names:
        path = ws / "stereo" / "depth_maps" / f"{name}.geometric.bin"
        path.parent.mkdir(parents=True, exist_ok=True)
        colmap_model.write_array(path, np.load(world / "depth" / (name.rsplit(".", 1)[0] + ".npy")).astype(np.float32))
    cfg = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={map_dir}", "out=unused",
                                      "map=depth", "segmentation=label_files", "map.depth_source=colmap",
                                      f"map.colmap_workspace={ws}"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    pipeline.Localizer(cfg, comps)
    path = ws / "stereo" / "depth_maps" / f"{names[0]}.geometric.bin"
    colmap_model.write_array(path, 2 * colmap_model.read_array(path))
    with pytest.raises(SemlocError, match=r"map part 'map' .* 1 depth file\(s\) changed"):
        pipeline.Localizer(cfg, comps)


DAMAGE = {
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]),
    "garbage": lambda p: p.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()),
    "empty": lambda p: p.write_bytes(b""),
    "deleted": lambda p: p.unlink(),
}
FILES = ["features.h5", "depth.h5", "semantics.h5", "visibility.h5", "points.ply", "retrieval.npz", "map.json"]


@pytest.mark.slow
def test_damaged_map_files_are_named_by_localize_and_rebuilt_by_build_map(copied, capsys):
    world, map_dir, cfg, comps = copied
    args = ["localize", f"dataset.path={world}", f"map_dir={map_dir}", f"out={map_dir.parent / 'res'}"]
    before = map_arrays(map_dir)
    for name in FILES:
        saved = (map_dir / name).read_bytes()
        for how, damage in DAMAGE.items():
            damage(map_dir / name)
            err = _one_line_error(capsys, args)
            assert name in err and ("damaged" in err or "missing" in err or "no map.json" in err) \
                and "semloc build-map" in err, (name, how, err)
            (map_dir / name).write_bytes(saved)
    for how in ("truncated", "deleted"):     # all at once; build-map rebuilds each part to the same arrays
        for name in FILES:
            if how != "deleted" or name != "map.json":
                DAMAGE[how](map_dir / name)
        pipeline.build_map(cfg, comps)
        after = map_arrays(map_dir)
        assert sorted(after) == sorted(before), how
        assert all(np.array_equal(before[k], after[k]) for k in before), how
    assert json.loads((map_dir / "map.json").read_text())["parts"]["map"]["done"]


def test_damaged_data_inside_an_intact_file_is_an_error_not_a_value(copied):
    """Every stored array carries a checksum (HDF5 fletcher32): flipped bytes in a depth map's data are
    reported with the file and the image, not read as depths."""
    world, map_dir, cfg, comps = copied
    md = MapDir.open_existing(map_dir)
    name = Dataset.open(world).database[0].name
    with h5py.File(map_dir / "depth.h5", "r") as f:
        offset = f[name.replace("/", "|")].id.get_offset() if f[name.replace("/", "|")].chunks is None else \
            f[name.replace("/", "|")].id.get_chunk_info(0).byte_offset
    raw = bytearray((map_dir / "depth.h5").read_bytes())
    raw[offset + 10: offset + 20] = bytes(255 - b for b in raw[offset + 10: offset + 20])
    (map_dir / "depth.h5").write_bytes(bytes(raw))
    with md.h5("depth.h5") as f, pytest.raises(SemlocError, match=f"depth.h5: the entry of '{name}' is damaged"):
        MapDir.get_array(f, "", name)


def test_a_truncated_image_is_refused_not_decoded_half_grey(copied):
    """OpenCV decodes a JPEG cut at 60 % (it only warns, the rest comes out grey); the dataset refuses it."""
    world, _, _, _ = copied
    ds = Dataset.open(world)
    name = ds.database[0].name
    path = world / "images" / name
    whole = path.read_bytes()
    path.write_bytes(whole + bytes(4096))                        # bytes after the image (motion photos): fine
    assert ds.image(name).pixels.shape[:2] == (ds.database[0].camera.height, ds.database[0].camera.width)
    path.write_bytes(whole[: int(len(whole) * 0.6)])
    assert cv2.imread(str(path)) is not None                     # what a reader without the check would use
    # cv2.imdecode (what the dataset reads with) refuses it in this OpenCV build; the end-marker check
    # refuses it where a decoder does not
    with pytest.raises(SemlocError, match=f"cannot read image .*{name}: (truncated|missing or corrupt)"):
        ds.image(name)


def test_label_files_read_elsewhere_are_fingerprinted_where_they_are_read(copied):
    """segmentation=label_files with another folder: a changed label file there makes the map stale."""
    world, map_dir, _, comps = copied
    shutil.copytree(world / "semantics", world / "labels2")
    cfg = semloc.compose("localize", [f"dataset.path={world}", f"map_dir={map_dir}", "out=unused", "map=depth",
                                      "segmentation=label_files", "+segmentation.folder=labels2"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    name = Dataset.open(world).database[0].name
    lab = world / "labels2" / name.replace(".jpg", ".png")
    cv2.imwrite(str(lab), np.zeros_like(cv2.imread(str(lab), cv2.IMREAD_UNCHANGED)))
    with pytest.raises(SemlocError, match=r"map part 'semantics' .* 1 label file\(s\) changed"):
        pipeline.Localizer(cfg, comps)
    pipeline.build_map(cfg, comps)
    with MapDir.open_existing(map_dir).h5("semantics.h5") as f:
        assert not MapDir.get_array(f, "", name).any()          # the new (all-zero) labels, not the old


def test_an_optional_map_file_is_missing_only_when_its_build_wrote_it(tmp_path):
    """lift_depth.h5 exists only for map=mvs lift_fill=neighbours: a finished map part that did not write
    it is intact without it; one that did (its parts say lift_depth) is rebuilt when the file is gone."""
    md = MapDir(tmp_path / "map")
    for name in ("depth.h5", "visibility.h5"):
        with h5py.File(md.path / name, "w"):
            pass
    z = np.zeros(0)
    write_points_ply(md.path / "points.ply", SemanticPoints(np.zeros((0, 3)), z.astype(np.uint8), z, z, np.zeros((0, 3)),
                                                            z, z.astype(np.uint16), np.zeros((0, 3)), z))
    md.begin_part("map", "h")
    md.finish_part("map", {"builder": "mvs", "parts": ["depth", "points", "visibility"]})
    found = md.drop_damaged()
    assert not any("lift_depth" in f for f in found) and md.meta["parts"]["map"].get("done")
    md.meta["parts"]["map"]["parts"].append("lift_depth")
    md._save()
    found = md.drop_damaged()
    assert any("lift_depth.h5 is missing" in f for f in found) and "map" not in md.meta["parts"]


def test_adopting_a_map_part_drops_a_stale_lift_depth_and_keeps_patchmatch_maps(tmp_path):
    """semloc compare adopts a finished map part from another pipeline's map: when that part wrote no
    lift_depth.h5, a stale one here is removed (it would be lifted by otherwise), and mvs_raw/ (reusable
    PatchMatch maps of an earlier map=mvs build here) stays. A damaged lift_depth.h5 that the finished
    part did not write is removed without rebuilding the part."""
    other, mine = MapDir(tmp_path / "other"), MapDir(tmp_path / "mine")
    for name in ("depth.h5", "visibility.h5"):
        with h5py.File(other.path / name, "w") as f:
            f["x"] = np.arange(3)
    (other.path / "points.ply").write_bytes(b"ply")
    other.begin_part("map", "depth-hash")
    other.finish_part("map", {"builder": "depth", "parts": ["depth", "points", "visibility"]})
    (mine.path / "mvs_raw").mkdir()
    (mine.path / "mvs_raw" / "db|0001.npz").write_bytes(b"raw")
    (mine.path / "lift_depth.h5").write_bytes(b"stale")
    assert mine.adopt_part(other, "map")
    assert not (mine.path / "lift_depth.h5").exists()
    assert (mine.path / "mvs_raw" / "db|0001.npz").read_bytes() == b"raw"
    with h5py.File(mine.path / "depth.h5", "r") as f:
        assert list(f["x"][()]) == [0, 1, 2]
    z = np.zeros(0)
    write_points_ply(mine.path / "points.ply", SemanticPoints(np.zeros((0, 3)), z.astype(np.uint8), z, z, np.zeros((0, 3)),
                                                              z, z.astype(np.uint16), np.zeros((0, 3)), z))
    (mine.path / "lift_depth.h5").write_bytes(b"damaged")
    found = mine.drop_damaged()
    assert any("lift_depth.h5" in f for f in found) and not (mine.path / "lift_depth.h5").exists()
    assert mine.meta["parts"]["map"].get("done")
