"""What a map was built from: a fingerprint of the dataset's database (its files, cameras and poses).

`MAP/database.json` records, per database image, the size, modification time and SHA-1 of its image
file and of its ground-truth depth and label files when the dataset has them, its camera and its pose,
and the same for the files of the SfM model (`sparse/`). Each map part records in `map.json` the digest
of the inputs it reads (`PART_INPUTS`), so a part built from other data is rebuilt by `build-map` and
refused by `localize`, which says what differs.

Checking is cheap, as in rsync and git: a file whose size and modification time are unchanged keeps its
recorded hash; only a changed (or touched) file is read and hashed again, so touching a file changes
nothing and a copied dataset with the same content gives the same digests.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from semloc.core.io import files
from semloc.core.io.dataset import Dataset, per_image_path
from semloc.core.io.files import file_digest

VERSION = 1
#: the inputs each kind of map part reads (a part `features/<label>` is of kind `features`)
PART_INPUTS = {
    "features": ("image",),
    "retrieval": ("image",),
    "semantics": ("image", "semantics"),
    "map": ("image", "depth", "semantics", "camera", "pose", "sparse"),
    "mvs": ("image", "camera", "pose", "sparse"),     # what SfM triangulation and PatchMatch read (map=mvs's caches)
}
_FILES = {"image": ("images", None), "depth": ("depth", ".npy"), "semantics": ("semantics", ".png")}


def _file(path: Path, old: dict | None) -> dict | None:
    """{size, mtime_ns, sha1} of a file (None when absent); the recorded entry when size and mtime match."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    if old and old.get("size") == st.st_size and old.get("mtime_ns") == st.st_mtime_ns:
        return old
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha1": file_digest(path)}


def of_dataset(ds: Dataset, previous: dict | None = None, label_path=None, depth_path=None) -> dict:
    """The database's fingerprint; hashes of `previous` (an earlier fingerprint) are reused for unchanged files.
    `label_path(name) -> Path`: where the segmenter reads an image's labels (a segmenter's `path_for`, as
    segmentation=label_files has), instead of DATASET/semantics/; `depth_path(name) -> Path | None`: where
    the map builder reads an image's depth (map=depth's `depth_path_for`, a COLMAP workspace), None for
    DATASET/depth/."""
    prev = (previous or {}).get("images", {}) if (previous or {}).get("version") == VERSION else {}
    images = {}
    for rec in ds.database:
        old = prev.get(rec.name, {})
        e = {}
        for key, (folder, suffix) in _FILES.items():
            path = ds.root / folder / rec.name if suffix is None else per_image_path(ds.root, folder, rec.name, suffix)
            if key == "semantics" and label_path is not None:
                where = label_path(rec.name)
                if where is None:            # the segmenter reads no label file (segmentation=none)
                    e[key] = None
                    continue
                path = Path(where)
            if key == "depth" and depth_path is not None and depth_path(rec.name) is not None:
                path = Path(depth_path(rec.name))
            e[key] = _file(path, old.get(key))
        cam = rec.camera
        e["camera"] = [cam.model, int(cam.width), int(cam.height), *map(float, cam.params)]
        p = rec.cam_from_world
        e["pose"] = None if p is None else [*map(float, p.qvec), *map(float, p.tvec)]
        images[rec.name] = e
    sparse_prev = (previous or {}).get("sparse", {}) if prev else {}
    sparse_dir = ds.root / "sparse"
    sparse = {f.name: _file(f, sparse_prev.get(f.name)) for f in sorted(sparse_dir.iterdir()) if f.is_file()} \
        if sparse_dir.is_dir() else {}
    return {"version": VERSION, "images": images, "sparse": sparse}


def of_components(ds: Dataset, comps, previous: dict | None = None) -> dict:
    """`of_dataset` with the files the components read where they read them (label and depth files)."""
    return of_dataset(ds, previous, getattr(comps.segmentation, "path_for", None),
                      getattr(comps.map, "depth_path_for", None))


def _value(entry, key: str):
    """What of an input counts: a file's content hash, or the camera / pose itself."""
    v = entry.get(key)
    return v["sha1"] if isinstance(v, dict) else v


def digest(fp: dict, part: str) -> str:
    """Digest of the inputs a map part reads (PART_INPUTS of its kind)."""
    keys = PART_INPUTS[part.split("/", 1)[0]]
    per_image = [(name, [_value(e, k) for k in keys if k != "sparse"]) for name, e in sorted(fp["images"].items())]
    payload = {"images": per_image, "inputs": list(keys)}
    if "sparse" in keys:
        payload["sparse"] = {n: _value(fp["sparse"], n) for n in sorted(fp["sparse"])}
    return hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def explain(recorded: dict | None, current: dict, part: str) -> str:
    """In words, what differs between the data a part was built from (`recorded`) and `current`."""
    if not recorded or recorded.get("version") != VERSION:
        return "the map records no fingerprint of the data it was built from"
    keys = PART_INPUTS[part.split("/", 1)[0]]
    old, new = recorded["images"], current["images"]
    out = []
    gone, added = sorted(set(old) - set(new)), sorted(set(new) - set(old))
    if gone:
        out.append(f"{len(gone)} database image(s) no longer in the dataset (e.g. {gone[0]})")
    if added:
        out.append(f"{len(added)} database image(s) not in the map (e.g. {added[0]})")
    for key in keys:
        if key == "sparse":
            if {n: _value(recorded["sparse"], n) for n in recorded["sparse"]} != \
                    {n: _value(current["sparse"], n) for n in current["sparse"]}:
                out.append("the SfM model (sparse/) changed")
            continue
        changed = sorted(n for n in set(old) & set(new) if _value(old[n], key) != _value(new[n], key))
        if changed:
            what = {"image": "image file", "depth": "depth file", "semantics": "label file"}.get(key, key)
            out.append(f"{len(changed)} {what}(s) changed (e.g. {changed[0]})")
    return "; ".join(out) or "its data fingerprint differs"


def same_content(a: dict, b: dict) -> bool:
    """Whether two fingerprints describe the same data (hashes, cameras, poses), whatever their file times."""
    return all(digest(a, part) == digest(b, part) for part in PART_INPUTS) if a.get("version") == b.get("version") else False


def read(path: Path) -> dict | None:
    """A recorded fingerprint, or None when absent or unreadable (then everything is hashed again)."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def write(path: Path, fp: dict) -> None:
    files.write_text(path, json.dumps(fp, sort_keys=True))
