"""The map directory (shared/DESIGN.md, "Map directory"): the one module that reads and writes it.

    MAP/map.json                  format version; per part: the hash of the config that built it, done flag
    MAP/features.h5               /<kind>/<image name>/{keypoints, scores, descriptors}
    MAP/retrieval/<label>.npz     global descriptors of the database (+ the retriever's fitted state)
    MAP/semantics.h5              /<image name> uint8 label map of each database image (segmenter output)
    MAP/depth.h5                  /<image name> z-depth (float16 or float32, 0 = unknown)
    MAP/points.ply                fused semantic points: x y z label d_min d_max vx vy vz theta n_obs bx by bz spread
    MAP/visibility.h5             /<image name> int32 indices of the points each database image sees

A part is rebuilt only when its config hash changed; per-image parts resume where they stopped
(images already in the HDF5 file are skipped). Whole files are written to a temporary name, then renamed.
"""
from __future__ import annotations

import hashlib
import json
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np

from .errors import SemlocError
from .types import LocalFeatures

FORMAT_VERSION = 1

POINT_FIELDS = [
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "u1"), ("d_min", "<f4"), ("d_max", "<f4"),
    ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4"), ("theta", "<f4"), ("n_obs", "<u2"),
    ("bx", "<f4"), ("by", "<f4"), ("bz", "<f4"), ("spread", "<f4"),
]
#: Version of the point file's fields; part of the map part's hash, so a map with older points is rebuilt.
POINTS_VERSION = 2
POINT_DTYPE = np.dtype(POINT_FIELDS)


def config_hash(node: Any) -> str:
    """Stable hash of a (resolved) config node or plain value."""
    from omegaconf import OmegaConf

    if OmegaConf.is_config(node):
        node = OmegaConf.to_container(node, resolve=True)
    return hashlib.sha1(json.dumps(node, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass
class SemanticPoints:
    """The fused map: xyz (N, 3) float64, labels (N,) uint8, visibility statistics of eq. (1)-(2)
    (core.semantic): d_min, d_max (N,) distances to the database cameras that see the point; the mean
    cone: view (N, 3) unit mean viewing direction (camera -> point), theta (N,) its half-angle in radians;
    n_obs (N,) observation count; the paper's cone: bisector (N, 3) v_m of the two extreme lines of sight,
    spread (N,) the angle between them in radians (its half-angle in eq. 2)."""

    xyz: np.ndarray
    labels: np.ndarray
    d_min: np.ndarray
    d_max: np.ndarray
    view: np.ndarray
    theta: np.ndarray
    n_obs: np.ndarray
    bisector: np.ndarray
    spread: np.ndarray

    def __len__(self) -> int:
        return len(self.xyz)

    def subset(self, idx: np.ndarray) -> "SemanticPoints":
        return SemanticPoints(self.xyz[idx], self.labels[idx], self.d_min[idx], self.d_max[idx], self.view[idx],
                              self.theta[idx], self.n_obs[idx], self.bisector[idx], self.spread[idx])


def write_points_ply(path: Path, pts: SemanticPoints) -> None:
    """Binary little-endian PLY with the statistics as vertex properties (readable by open3d/meshlab for xyz)."""
    arr = np.zeros(len(pts), POINT_DTYPE)
    arr["x"], arr["y"], arr["z"] = pts.xyz.T
    arr["label"], arr["d_min"], arr["d_max"] = pts.labels, pts.d_min, pts.d_max
    arr["vx"], arr["vy"], arr["vz"] = pts.view.T
    arr["theta"], arr["n_obs"] = pts.theta, pts.n_obs
    arr["bx"], arr["by"], arr["bz"] = pts.bisector.T
    arr["spread"] = pts.spread
    types = {"<f4": "float", "u1": "uchar", "<u2": "ushort"}
    header = ["ply", "format binary_little_endian 1.0", "comment semloc semantic points v%d" % FORMAT_VERSION,
              f"element vertex {len(arr)}"]
    header += [f"property {types[t]} {name}" for name, t in POINT_FIELDS] + ["end_header"]
    _atomic_bytes(path, ("\n".join(header) + "\n").encode() + arr.tobytes())


def read_points_ply(path: Path) -> SemanticPoints:
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    n = int(next(l for l in header if l.startswith("element vertex")).split()[-1])
    names = [l.split()[-1] for l in header if l.startswith("property")]
    if names != [f for f, _ in POINT_FIELDS]:
        raise SemlocError(f"{path}: not a semloc semantic point file (properties {names}); rebuild the map")
    arr = np.frombuffer(data, POINT_DTYPE, count=n, offset=end)
    return SemanticPoints(
        np.stack([arr["x"], arr["y"], arr["z"]], 1).astype(np.float64), arr["label"].copy(), arr["d_min"].astype(np.float64),
        arr["d_max"].astype(np.float64), np.stack([arr["vx"], arr["vy"], arr["vz"]], 1).astype(np.float64),
        arr["theta"].astype(np.float64), arr["n_obs"].astype(np.int64),
        np.stack([arr["bx"], arr["by"], arr["bz"]], 1).astype(np.float64), arr["spread"].astype(np.float64),
    )


def _atomic_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def h5_key(name: str) -> str:
    # HDF5 paths use '/' as separator already; keep names readable but unambiguous
    return name.replace("/", "|")


class MapDir:
    """A map directory with per-part config hashes."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self._meta_path = self.path / "map.json"
        self.meta = json.loads(self._meta_path.read_text()) if self._meta_path.exists() else {"format_version": FORMAT_VERSION, "parts": {}}
        if self.meta.get("format_version") != FORMAT_VERSION:
            raise SemlocError(f"{self.path} has map format {self.meta.get('format_version')}, semloc reads {FORMAT_VERSION}: rebuild it")

    @classmethod
    def open_existing(cls, path: str | Path) -> "MapDir":
        if not (Path(path) / "map.json").exists():
            raise SemlocError(f"{path} is not a semloc map (no map.json); build it with `semloc build-map ... map_dir={path}`")
        return cls(path)

    # -- parts --------------------------------------------------------------------------------------
    def part_done(self, part: str, digest: str) -> bool:
        p = self.meta["parts"].get(part)
        return bool(p and p["hash"] == digest and p.get("done"))

    def begin_part(self, part: str, digest: str) -> bool:
        """Start (or resume) a part; returns True when earlier per-image output may be kept (same hash)."""
        p = self.meta["parts"].get(part)
        resume = bool(p and p["hash"] == digest)
        self.meta["parts"][part] = {"hash": digest, "done": False}
        self._save()
        return resume

    def finish_part(self, part: str, info: dict | None = None) -> None:
        self.meta["parts"][part].update({"done": True, **(info or {})})
        self._save()

    #: the files each part owns (features/<label> owns a group of features.h5)
    PART_FILES = {"retrieval": ("retrieval.npz",), "semantics": ("semantics.h5",),
                  "map": ("depth.h5", "points.ply", "visibility.h5", "mvs_raw.h5")}

    def adopt_part(self, other: "MapDir", part: str) -> bool:
        """Copy a finished part from another map directory when it was built with the same config hash
        (how `semloc compare` shares stages between pipelines). Returns True when copied."""
        import shutil

        mine, theirs = self.meta["parts"].get(part), other.meta["parts"].get(part)
        if not theirs or not theirs.get("done") or (mine and mine.get("done") and mine["hash"] == theirs["hash"]):
            return False
        if part.startswith("features/"):
            label = part.split("/", 1)[1]
            with h5py.File(other.path / "features.h5", "r") as src, h5py.File(self.path / "features.h5", "a") as dst:
                if label in dst:
                    del dst[label]
                src.copy(src[label], dst, name=label)
        else:
            for name in self.PART_FILES[part]:
                if (other.path / name).exists():
                    tmp = self.path / (name + ".adopt")
                    shutil.copyfile(other.path / name, tmp)
                    os.replace(tmp, self.path / name)
            if part == "map" and (other.path / "sfm").is_dir():
                shutil.copytree(other.path / "sfm", self.path / "sfm", dirs_exist_ok=True)
        self.meta["parts"][part] = dict(theirs)
        self._save()
        return True

    def require(self, part: str) -> dict:
        p = self.meta["parts"].get(part)
        if not p or not p.get("done"):
            raise SemlocError(f"map {self.path} has no finished part {part!r}; run `semloc build-map` with this pipeline")
        return p

    def _save(self) -> None:
        _atomic_bytes(self._meta_path, json.dumps(self.meta, indent=1, sort_keys=True).encode())

    # -- per-image HDF5 stores ------------------------------------------------------------------------
    @contextmanager
    def h5(self, name: str, mode: str = "r") -> Iterator[h5py.File]:
        path = self.path / name
        if mode == "r" and not path.exists():
            raise SemlocError(f"{path} is missing; rebuild the map")
        with h5py.File(path, mode) as f:
            yield f

    def reset_file(self, name: str) -> None:
        (self.path / name).unlink(missing_ok=True)

    @staticmethod
    def has(f: h5py.File, group: str, name: str) -> bool:
        return f"{group}/{h5_key(name)}" in f if group else h5_key(name) in f

    @staticmethod
    def put_array(f: h5py.File, group: str, name: str, arr: np.ndarray, compress: bool = True) -> None:
        key = f"{group}/{h5_key(name)}" if group else h5_key(name)
        if key in f:
            del f[key]
        f.create_dataset(key, data=arr, compression="gzip" if compress else None, compression_opts=1 if compress else None)

    @staticmethod
    def get_array(f: h5py.File, group: str, name: str) -> np.ndarray:
        key = f"{group}/{h5_key(name)}" if group else h5_key(name)
        if key not in f:
            raise SemlocError(f"{f.filename} has no entry for {name!r}; rebuild the map")
        return f[key][()]

    @staticmethod
    def put_features(f: h5py.File, kind: str, name: str, feats: LocalFeatures, half: bool = True) -> None:
        key = f"{kind}/{h5_key(name)}"
        if key in f:
            del f[key]
        g = f.create_group(key)
        g.create_dataset("keypoints", data=feats.keypoints)
        g.create_dataset("scores", data=feats.scores)
        g.create_dataset("descriptors", data=feats.descriptors.astype(np.float16 if half else np.float32))  # half: half the size
        g.attrs["complete"] = True  # written last: an interrupted write is redone on resume

    @staticmethod
    def has_features(f: h5py.File, kind: str, name: str) -> bool:
        key = f"{kind}/{h5_key(name)}"
        return key in f and bool(f[key].attrs.get("complete", False))

    @staticmethod
    def get_features(f: h5py.File, kind: str, name: str) -> LocalFeatures:
        key = f"{kind}/{h5_key(name)}"
        if key not in f:
            raise SemlocError(f"{f.filename} has no {kind} features of {name!r}; rebuild the map")
        g = f[key]
        return LocalFeatures(kind, g["keypoints"][()], g["scores"][()], g["descriptors"][()].astype(np.float32))


def write_semantic_points(md: MapDir, points: SemanticPoints, obs_pt: np.ndarray, obs_img: np.ndarray, names: list[str]) -> None:
    """points.ply and visibility.h5 (indices of the points each database image sees), each written
    under a temporary name and renamed."""
    write_points_ply(md.path / "points.ply.part", points)
    (md.path / "points.ply.part").replace(md.path / "points.ply")
    md.reset_file("visibility.h5.part")
    with md.h5("visibility.h5.part", "w") as f:
        order = np.argsort(obs_img, kind="stable")
        bounds = np.searchsorted(obs_img[order], np.arange(len(names) + 1))
        for k, name in enumerate(names):
            md.put_array(f, "", name, obs_pt[order[bounds[k] : bounds[k + 1]]].astype(np.int32))
    (md.path / "visibility.h5.part").replace(md.path / "visibility.h5")


def store_depths(md: MapDir, records, load, dtype: str) -> None:
    """depth.h5: `load(record) -> (H, W) float32` for each database record not stored yet (resumable)."""
    from tqdm import tqdm

    with md.h5("depth.h5", "a") as f:
        for rec in tqdm(records, desc="depth maps", unit="img"):
            if not md.has(f, "", rec.name):
                md.put_array(f, "", rec.name, np.asarray(load(rec), np.float32).astype(dtype))
