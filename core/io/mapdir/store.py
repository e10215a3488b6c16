"""HDF5 stores of a map (one entry per database image, every array checksummed), the per-image staging
store of a part being built (ImageStore: one .npz per image, resumable), and the packing of a finished
part into its file."""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from semloc.core.errors import SemlocError
from semloc.core.io import files
from semloc.core.io.mapdir.points import write_points_ply
from semloc.core.types import LocalFeatures, SemanticPoints

if TYPE_CHECKING:
    from semloc.core.io.mapdir.directory import MapDir


def h5_key(name: str) -> str:
    # HDF5 paths use '/' as separator already; keep names readable but unambiguous
    return name.replace("/", "|")


def has(f: h5py.File, group: str, name: str) -> bool:
    return f"{group}/{h5_key(name)}" in f if group else h5_key(name) in f

def put_array(f: h5py.File, group: str, name: str, arr: np.ndarray, compress: bool = True) -> None:
    key = f"{group}/{h5_key(name)}" if group else h5_key(name)
    if key in f:
        del f[key]
    f.create_dataset(key, data=arr, compression="gzip" if compress else None, compression_opts=1 if compress else None,
                     fletcher32=arr.size > 0)   # a checksum per chunk: damaged data is an error, never read silently

def get_array(f: h5py.File, group: str, name: str) -> np.ndarray:
    key = f"{group}/{h5_key(name)}" if group else h5_key(name)
    if key not in f:
        raise SemlocError(f"{f.filename} has no entry for {name!r}; rebuild the map")
    try:
        return f[key][()]
    except OSError as exc:
        raise _damaged(f, name, exc) from None

def put_features(f: h5py.File, kind: str, name: str, feats: LocalFeatures, half: bool = True) -> None:
    """Features of an image under /<kind>/<name>; descriptors as float16 when `half` (half the size)."""
    put_feature_arrays(f, kind, name, feats.keypoints, feats.scores,
                              feats.descriptors.astype(np.float16) if half else feats.descriptors,
                              feats.image_size)

def put_feature_arrays(f: h5py.File, kind: str, name: str, keypoints, scores, descriptors,
                       image_size: tuple[int, int] | None = None) -> None:
    key = f"{kind}/{h5_key(name)}"
    if key in f:
        del f[key]
    g = f.create_group(key)
    check = len(keypoints) > 0        # per-chunk checksums (HDF5 cannot checksum empty datasets)
    g.create_dataset("keypoints", data=keypoints, fletcher32=check)
    g.create_dataset("scores", data=scores, fletcher32=check)
    g.create_dataset("descriptors", data=descriptors, fletcher32=check)
    if image_size is not None:
        g.attrs["image_size"] = np.asarray(image_size, np.int64)   # (width, height), for LightGlue
    g.attrs["complete"] = True  # written last: an interrupted write is redone on resume

def has_features(f: h5py.File, kind: str, name: str) -> bool:
    key = f"{kind}/{h5_key(name)}"
    return key in f and bool(f[key].attrs.get("complete", False))

def get_features(f: h5py.File, kind: str, name: str) -> LocalFeatures:
    key = f"{kind}/{h5_key(name)}"
    if key not in f:
        raise SemlocError(f"{f.filename} has no {kind} features of {name!r}; rebuild the map")
    g = f[key]
    try:
        size = g.attrs.get("image_size")
        return LocalFeatures(kind, g["keypoints"][()], g["scores"][()], g["descriptors"][()].astype(np.float32),
                             None if size is None else tuple(int(v) for v in size))
    except OSError as exc:
        raise _damaged(f, name, exc) from None


def _damaged(f: h5py.File, name: str, exc: Exception) -> SemlocError:
    return SemlocError(f"{f.filename}: the entry of {name!r} is damaged ({str(exc).splitlines()[0]}); delete the file "
                       "and rerun `semloc build-map` (a finished part whose file is missing is rebuilt)")


class ImageStore:
    """Per-image arrays of a map part while it is built: one `.npz` per image under a folder of the map,
    each written under a temporary name and renamed, so a killed build loses at most the image in flight
    (an HDF5 file written in place is not crash-safe: docs/scaling.md, "Killed builds"). A finished part is
    packed into its HDF5 file (`pack_arrays`, `pack_features`), also under a temporary name."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def _path(self, name: str) -> Path:
        return self.root / (h5_key(name) + ".npz")

    def has(self, name: str) -> bool:
        return self._path(name).is_file()

    def put(self, name: str, **arrays: np.ndarray) -> None:
        path = self._path(name)
        with files.atomic_path(path, f".{os.getpid()}.tmp") as tmp, open(tmp, "wb") as fh:   # a shared store
            np.savez(fh, **arrays)                                                             # (query cache)

    def get(self, name: str) -> dict[str, np.ndarray]:
        path = self._path(name)
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise SemlocError(f"{path} is missing; rebuild the map") from None
        except Exception as exc:   # a file damaged after it was renamed into place (disk, user)
            raise SemlocError(f"{path} is damaged ({type(exc).__name__}: {exc}); delete it and rerun "
                              "`semloc build-map` (that image is redone)") from None

    def clear(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


def atomic_h5(path: Path, fill, keep_from: Path | None = None) -> None:
    """Write an HDF5 file under a temporary name (starting from a copy of `keep_from`), then rename."""
    with files.atomic_path(path) as tmp:
        tmp.unlink(missing_ok=True)
        if keep_from is not None and keep_from.exists():
            shutil.copyfile(keep_from, tmp)
        with h5py.File(tmp, "a") as f:
            fill(f)


def pack_arrays(md: "MapDir", filename: str, names, store: ImageStore, key: str, compress: bool = True) -> None:
    """MAP/<filename>: /<image name> = array `key` of each image's stored entry (the whole file is one part)."""
    def fill(f):
        for name in names:
            md.put_array(f, "", name, store.get(name)[key], compress)

    atomic_h5(md.path / filename, fill)


def pack_features(md: "MapDir", kind: str, names, store: ImageStore) -> None:
    """features.h5 with group `kind` replaced by the stored features (the other kinds kept)."""
    path = md.path / "features.h5"

    def fill(f):
        if kind in f:
            del f[kind]
        for name in names:
            a = store.get(name)
            size = a["image_size"] if "image_size" in a else None
            put_feature_arrays(f, kind, name, a["keypoints"], a["scores"], a["descriptors"], size)

    atomic_h5(path, fill, keep_from=path)


def write_semantic_points(md: "MapDir", points: SemanticPoints, obs_pt: np.ndarray, obs_img: np.ndarray, names: list[str]) -> None:
    """points.ply and visibility.h5 (indices of the points each database image sees), each written
    under a temporary name and renamed."""
    write_points_ply(md.path / "points.ply", points)
    order = np.argsort(obs_img, kind="stable")
    bounds = np.searchsorted(obs_img[order], np.arange(len(names) + 1))

    def fill(f):
        for k, name in enumerate(names):
            put_array(f, "", name, obs_pt[order[bounds[k] : bounds[k + 1]]].astype(np.int32))

    atomic_h5(md.path / "visibility.h5", fill)


def store_depths(md: "MapDir", records, load, dtype: str) -> None:
    """depth.h5: `load(record) -> (H, W) float32` for each database record, one image at a time into the
    staging store (resumable: a killed build redoes at most one image), then packed into depth.h5."""
    from tqdm import tqdm

    store = md.staging("map/depth")
    for rec in tqdm(records, desc="depth maps", unit="img"):
        if not store.has(rec.name):
            store.put(rec.name, depth=np.asarray(load(rec), np.float32).astype(dtype))
    pack_arrays(md, "depth.h5", [r.name for r in records], store, "depth")
