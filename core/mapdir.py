"""The map directory (shared/DESIGN.md, "Map directory"): the one module that reads and writes it.

    MAP/map.json                  format version; per part: the hash of the config that built it, done flag
    MAP/features.h5               /<kind>/<image name>/{keypoints, scores, descriptors}
    MAP/retrieval/<label>.npz     global descriptors of the database (+ the retriever's fitted state)
    MAP/semantics.h5              /<image name> uint8 label map of each database image (segmenter output)
    MAP/depth.h5                  /<image name> z-depth (float16 or float32, 0 = unknown)
    MAP/lift_depth.h5             map=mvs lift_fill=neighbours only: /<image name> the depth keypoints lift by
    MAP/points.ply                fused semantic points: x y z label d_min d_max vx vy vz theta n_obs bx by bz spread
    MAP/visibility.h5             /<image name> int32 indices of the points each database image sees
    MAP/database.json             fingerprint of the database the map was built from (core.fingerprint)
    MAP/staging/<part>/           per-image results of an unfinished part, one .npz per image (ImageStore)
    MAP/.lock                     held (flock) by the one build-map writing the map

A part is rebuilt when its config hash or the digest of the data it reads changed. Per-image parts
resume where they stopped: each image's result is staged in its own file (temporary name, then rename),
and the finished part is packed into its HDF5 file, also written under a temporary name and renamed.
Every stored array carries an HDF5 fletcher32 checksum.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np

from .errors import SemlocError
from .types import LocalFeatures

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1

#: descriptors of MAP/.lock files this process holds locked. A forked worker (core.executor) shares their
#: open file: it lets go of its copy, so the lock goes with this process, not with a worker that outlives it
#: (a worker's fd is pointed at /dev/null, not closed: its number stays taken, nothing reuses it).
_HELD: set[int] = set()


def _let_go_of_locks() -> None:
    if _HELD:
        null = os.open(os.devnull, os.O_RDONLY)
        for fd in _HELD:
            os.dup2(null, fd)
        os.close(null)
        _HELD.clear()


os.register_at_fork(after_in_child=_let_go_of_locks)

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


def _ply_header(path: Path) -> tuple[int, int]:
    """(header length, point count) of a semloc point file, checked against the file's size."""
    path = Path(path)
    if not path.exists():
        raise SemlocError(f"{path} is missing; rerun `semloc build-map` (it rebuilds the map part)")
    with open(path, "rb") as fh:
        head = fh.read(4096)
    try:
        end = head.index(b"end_header\n") + len(b"end_header\n")
        header = head[:end].decode().splitlines()
        n = int(next(l for l in header if l.startswith("element vertex")).split()[-1])
    except (ValueError, StopIteration, UnicodeDecodeError, IndexError):
        raise SemlocError(f"{path} is damaged (no readable PLY header); rerun `semloc build-map` (it rebuilds the map part)") from None
    names = [l.split()[-1] for l in header if l.startswith("property")]
    if names != [f for f, _ in POINT_FIELDS]:
        raise SemlocError(f"{path}: not a semloc semantic point file (properties {names}); rebuild the map")
    size = path.stat().st_size
    if size - end != n * POINT_DTYPE.itemsize:
        raise SemlocError(f"{path} is truncated or damaged ({size - end} bytes of points, {n} points need "
                          f"{n * POINT_DTYPE.itemsize}); rerun `semloc build-map` (it rebuilds the map part)")
    return end, n


def read_points_ply(path: Path) -> SemanticPoints:
    end, n = _ply_header(path)
    data = Path(path).read_bytes()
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

    def __init__(self, path: str | Path, strict: bool = False) -> None:
        """Open (or create) a map directory; a damaged map.json is an error when `strict` (localize),
        else logged and the map is rebuilt (build-map)."""
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self._meta_path = self.path / "map.json"
        self._strict = strict
        self._load()

    def reload(self) -> None:
        """Read map.json again (what a writer changed since)."""
        self._load()

    def _load(self) -> None:
        strict = self._strict
        self.meta = {"format_version": FORMAT_VERSION, "parts": {}}
        if self._meta_path.exists():
            try:
                self.meta = json.loads(self._meta_path.read_text())
                if not isinstance(self.meta.get("parts"), dict):
                    raise ValueError("no 'parts' table")
            except ValueError as exc:
                if strict:
                    raise SemlocError(f"{self._meta_path} is damaged ({exc}); rebuild the map with `semloc build-map` "
                                      f"(map_dir={self.path}: every part is rebuilt)") from None
                logger.warning("%s is damaged (%s): every part of the map is rebuilt", self._meta_path, exc)
                self.meta = {"format_version": FORMAT_VERSION, "parts": {}}
        if self.meta.get("format_version") != FORMAT_VERSION:
            raise SemlocError(f"{self.path} has map format {self.meta.get('format_version')}, semloc reads {FORMAT_VERSION}: rebuild it")

    @classmethod
    def open_existing(cls, path: str | Path) -> "MapDir":
        if not (Path(path) / "map.json").exists():
            raise SemlocError(f"{path} is not a semloc map (no map.json); build it with `semloc build-map ... map_dir={path}`")
        return cls(path, strict=True)

    # -- parts --------------------------------------------------------------------------------------
    def part_done(self, part: str, digest: str, data: str | None = None) -> bool:
        """Whether `part` is finished with config hash `digest` (and, given, data digest `data`)."""
        p = self.meta["parts"].get(part)
        return bool(p and p["hash"] == digest and p.get("done") and (data is None or p.get("data") == data))

    def begin_part(self, part: str, digest: str, data: str | None = None) -> bool:
        """Start (or resume) a part; returns True when earlier per-image output may be kept (same config
        hash and same data digest)."""
        p = self.meta["parts"].get(part)
        resume = bool(p and p["hash"] == digest and p.get("data") == data)
        self.meta["parts"][part] = {"hash": digest, "data": data, "done": False}
        if resume and p.get("stages"):      # the time already spent on its stages (StageClock)
            self.meta["parts"][part]["stages"] = p["stages"]
        self._save()
        return resume

    def finish_part(self, part: str, info: dict | None = None) -> None:
        self.meta["parts"][part].update({"done": True, **(info or {})})
        self._save()
        self.staging(part).clear()      # after map.json says done: a kill in between redoes only the packing

    def reset_part(self, part: str) -> None:
        """Forget a part (its files are rebuilt); its staged per-image results are dropped too."""
        self.meta["parts"].pop(part, None)
        self._save()
        self.staging(part).clear()

    #: the files each part owns (features/<label> owns a group of features.h5)
    PART_FILES = {"retrieval": ("retrieval.npz",), "semantics": ("semantics.h5",),
                  "map": ("depth.h5", "points.ply", "visibility.h5", "lift_depth.h5", "mvs_raw")}

    def adopt_part(self, other: "MapDir", part: str) -> bool:
        """Copy a finished part from another map directory when it was built with the same config hash
        (how `semloc compare` shares stages between pipelines). Returns True when copied."""
        mine, theirs = self.meta["parts"].get(part), other.meta["parts"].get(part)
        if not theirs or not theirs.get("done") or (mine and mine.get("done") and mine["hash"] == theirs["hash"]
                                                     and mine.get("data") == theirs.get("data")):
            return False
        self.reset_part(part)       # not done while its files are swapped: a kill here leaves it to rebuild
        if part.startswith("features/"):
            label = part.split("/", 1)[1]

            def fill(dst):
                if label in dst:
                    del dst[label]
                with h5py.File(other.path / "features.h5", "r") as src:
                    src.copy(src[label], dst, name=label)

            _atomic_h5(self.path / "features.h5", fill, keep_from=self.path / "features.h5")
        else:
            for name in self.PART_FILES[part]:
                if (other.path / name).is_dir():
                    shutil.rmtree(self.path / name, ignore_errors=True)
                    shutil.copytree(other.path / name, self.path / name)
                elif (other.path / name).exists():
                    tmp = self.path / (name + ".adopt")
                    shutil.copyfile(other.path / name, tmp)
                    os.replace(tmp, self.path / name)
                elif name in self.OPTIONAL_FILES:   # the other map's part did not write it: no stale copy here
                    (self.path / name).unlink(missing_ok=True)   # (mvs_raw/ stays: PatchMatch maps are reusable)
            if part == "map" and (other.path / "sfm").is_dir():
                shutil.copytree(other.path / "sfm", self.path / "sfm", dirs_exist_ok=True)
        self.meta["parts"][part] = dict(theirs)
        self._save()
        return True

    def _holder(self, fh) -> str:
        """Who holds the lock, from what the writer wrote into MAP/.lock: a live builder, or readers."""
        import socket

        fh.seek(0)
        who = fh.read().strip()
        try:
            words = who.split()
            if words[4] != socket.gethostname():
                return f"being built by {who}"   # another machine (shared disk): its pid cannot be checked here
            os.kill(int(words[2]), 0)     # a writer that ended leaves its line; only a live one counts
            return f"being built by {who}"
        except (IndexError, ValueError, ProcessLookupError, PermissionError):
            return "being read by a semloc localize or compare"

    def _flock(self, shared: bool, advice: str):
        """MAP/.lock opened and flock'ed (shared or exclusive, never waiting); held until the file is closed.
        A lock held the other way is an error naming its holder and `advice`."""
        import fcntl

        fh = open(self.path / ".lock", "a+")
        try:
            fcntl.flock(fh, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            who = self._holder(fh)
            fh.close()
            raise SemlocError(f"{self.path} is {who}; {advice}") from None
        _HELD.add(fh.fileno())
        return fh

    @contextmanager
    def lock(self) -> Iterator[None]:
        """One writer at a time, and no reader while it writes: an exclusive lock on MAP/.lock
        (fcntl.flock; `reading` takes it shared). The kernel releases it when the process ends, however it
        ends, so a killed build never leaves the map locked."""
        import socket
        import time

        fh = self._flock(False, "wait until it finishes, or build into another map_dir")
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(f"semloc pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
            fh.flush()
            self._load()        # what the previous writer left, not what was read before the lock
            yield
        finally:
            _HELD.discard(fh.fileno())
            try:
                fh.seek(0)
                fh.truncate()
            finally:
                fh.close()       # closing the file releases the lock

    @contextmanager
    def reading(self) -> Iterator[None]:
        """A shared lock on MAP/.lock while the map is read (localize): readers do not block each other, a
        build in progress is an error naming it, and a build started while readers hold it stops with a
        message, so a query never mixes files of two builds."""
        try:
            fh = self._flock(True, "localize once it has finished")
        except OSError:          # MAP/.lock cannot be opened (a read-only disk): nobody can be building it
            yield
            return
        try:
            yield
        finally:
            _HELD.discard(fh.fileno())
            fh.close()

    #: the files of a map and the parts whose output they hold
    FILE_PARTS = {"features.h5": "features/", "semantics.h5": "semantics", "depth.h5": "map", "visibility.h5": "map",
                  "points.ply": "map", "retrieval.npz": "retrieval", "lift_depth.h5": "map"}
    #: files only some builds of their part write: {file: the MapHandle part that says it was written}
    OPTIONAL_FILES = {"lift_depth.h5": "lift_depth"}

    def drop_damaged(self) -> list[str]:
        """Damaged or missing part files (an HDF5 file that does not open, a PLY whose size disagrees with its
        header, an npz that is not a readable zip, a finished part's file or feature group that is gone) are
        removed and the parts they hold forgotten, so build-map rebuilds them. One line per finding."""
        import zipfile

        found = []
        for name, owner in self.FILE_PARTS.items():
            path = self.path / name
            owners = [p for p in self.meta["parts"] if p == owner or (owner.endswith("/") and p.startswith(owner))]
            done = [p for p in owners if self.meta["parts"][p].get("done")]
            if name in self.OPTIONAL_FILES:
                done = [p for p in done if self.OPTIONAL_FILES[name] in self.meta["parts"][p].get("parts", ())]
            if not path.exists():
                for part in done:       # a finished part without its file (deleted by hand): rebuilt
                    found.append(f"{path} is missing: part {part!r} is rebuilt")
                    self.reset_part(part)
                continue
            try:
                if name.endswith(".h5"):
                    with h5py.File(path, "r") as f:
                        f.visit(lambda _: None)
                        gone = [p for p in done if p.startswith("features/") and p.split("/", 1)[1] not in f]
                    for part in gone:
                        found.append(f"{path} has no group for part {part!r}: it is rebuilt")
                        self.reset_part(part)
                elif name.endswith(".ply"):
                    _ply_header(path)
                else:
                    with zipfile.ZipFile(path) as z:
                        z.namelist()
            except Exception as exc:  # any failure to read is damage; the part is rebuilt
                found.append(f"{path}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
                path.unlink()
                for part in owners:     # (an optional file no finished part wrote is only removed)
                    if name not in self.OPTIONAL_FILES or part in done or not self.meta["parts"][part].get("done"):
                        self.reset_part(part)
        staging = self.path / "staging"
        for folder in sorted(p for p in staging.rglob("*") if p.is_dir()) if staging.is_dir() else []:
            rel = folder.relative_to(staging).as_posix()
            part = rel if rel in self.meta["parts"] else rel.split("/", 1)[0]    # map/depth belongs to map
            if (self.meta["parts"].get(part) or {}).get("done") and folder.exists():
                shutil.rmtree(folder, ignore_errors=True)   # killed after the part finished, before its cleanup
        return found

    def part_data(self, part: str) -> str | None:
        """The data digest a part is (being) built from (core.fingerprint), None when not recorded."""
        return (self.meta["parts"].get(part) or {}).get("data")

    def staging(self, part: str) -> ImageStore:
        """The per-image store of a part being built (MAP/staging/<part>), cleared when the part finishes."""
        return ImageStore(self.path / "staging" / part)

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
            raise SemlocError(f"{path} is missing; rerun `semloc build-map` with map_dir={self.path} (it rebuilds "
                              "the parts whose files are missing)")
        try:
            f = h5py.File(path, mode)
        except OSError as exc:
            raise SemlocError(f"{path} is damaged or truncated ({exc}); rerun `semloc build-map` with map_dir={self.path} "
                              "(it rebuilds the parts in damaged files)") from None
        with f:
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
        f.create_dataset(key, data=arr, compression="gzip" if compress else None, compression_opts=1 if compress else None,
                         fletcher32=arr.size > 0)   # a checksum per chunk: damaged data is an error, never read silently

    @staticmethod
    def get_array(f: h5py.File, group: str, name: str) -> np.ndarray:
        key = f"{group}/{h5_key(name)}" if group else h5_key(name)
        if key not in f:
            raise SemlocError(f"{f.filename} has no entry for {name!r}; rebuild the map")
        try:
            return f[key][()]
        except OSError as exc:
            raise _damaged(f, name, exc) from None

    @staticmethod
    def put_features(f: h5py.File, kind: str, name: str, feats: LocalFeatures, half: bool = True) -> None:
        """Features of an image under /<kind>/<name>; descriptors as float16 when `half` (half the size)."""
        MapDir.put_feature_arrays(f, kind, name, feats.keypoints, feats.scores,
                                  feats.descriptors.astype(np.float16) if half else feats.descriptors,
                                  feats.image_size)

    @staticmethod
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
        try:
            size = g.attrs.get("image_size")
            return LocalFeatures(kind, g["keypoints"][()], g["scores"][()], g["descriptors"][()].astype(np.float32),
                                 None if size is None else tuple(int(v) for v in size))
        except OSError as exc:
            raise _damaged(f, name, exc) from None


class StageClock:
    """Times the stages of a part into map.json: parts.<part>.stages.<stage> = {seconds, [reused]}. Seconds
    add up over the runs of one build (a killed build's resume keeps what the earlier runs spent; a stage
    interrupted by a kill keeps its time up to its last tick); `reused` marks a stage whose result was
    already on disk from an earlier build (its seconds are this build's, not what the result cost)."""

    TICK_SECONDS = 10.0

    def __init__(self, md: "MapDir", part: str) -> None:
        self.md, self.part = md, part

    def _stages(self) -> dict:
        return self.md.meta["parts"][self.part].setdefault("stages", {})

    @contextmanager
    def __call__(self, stage: str) -> Iterator["_Stage"]:
        st = _Stage(self, self._stages().setdefault(stage, {"seconds": 0.0}))
        try:
            yield st
        finally:
            st.save()

    def total(self) -> float:
        return round(sum(v.get("seconds", 0.0) for v in self._stages().values()), 2)


class _Stage:
    def __init__(self, clock: StageClock, rec: dict) -> None:
        self.clock, self.rec, self.base = clock, rec, float(rec.get("seconds", 0.0))
        self.t0 = self.last = time.time()

    def reused(self) -> None:
        """The stage found its result on disk; `reused` unless an earlier run of this build computed it."""
        if self.base == 0:
            self.rec["reused"] = True

    def tick(self) -> None:
        """Save the time so far (at most every TICK_SECONDS): a kill loses less than that."""
        if time.time() - self.last >= StageClock.TICK_SECONDS:
            self.save()

    def save(self) -> None:
        self.last = time.time()
        self.rec["seconds"] = round(self.base + self.last - self.t0, 2)
        self.clock.md._save()


def _damaged(f: h5py.File, name: str, exc: Exception) -> SemlocError:
    return SemlocError(f"{f.filename}: the entry of {name!r} is damaged ({str(exc).splitlines()[0]}); delete the file "
                       "and rerun `semloc build-map` (a finished part whose file is missing is rebuilt)")


class ImageStore:
    """Per-image arrays of a map part while it is built: one `.npz` per image under a folder of the map,
    each written under a temporary name and renamed, so a killed build loses at most the image in flight.
    (An HDF5 file written in place is not crash-safe: killed during PatchMatch, `mvs_raw.h5` was left
    unreadable, "bad object header version number", three times out of three.) A finished part is packed
    into its HDF5 file (`pack_arrays`, `pack_features`), also under a temporary name."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def _path(self, name: str) -> Path:
        return self.root / (h5_key(name) + ".npz")

    def has(self, name: str) -> bool:
        return self._path(name).is_file()

    def put(self, name: str, **arrays: np.ndarray) -> None:
        path = self._path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")    # a shared store (query cache): one per writer
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)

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


def _atomic_h5(path: Path, fill, keep_from: Path | None = None) -> None:
    """Write an HDF5 file under a temporary name (starting from a copy of `keep_from`), then rename."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    if keep_from is not None and keep_from.exists():
        shutil.copyfile(keep_from, tmp)
    with h5py.File(tmp, "a") as f:
        fill(f)
    os.replace(tmp, path)


def pack_arrays(md: MapDir, filename: str, names, store: ImageStore, key: str, compress: bool = True) -> None:
    """MAP/<filename>: /<image name> = array `key` of each image's stored entry (the whole file is one part)."""
    def fill(f):
        for name in names:
            md.put_array(f, "", name, store.get(name)[key], compress)

    _atomic_h5(md.path / filename, fill)


def pack_features(md: MapDir, kind: str, names, store: ImageStore) -> None:
    """features.h5 with group `kind` replaced by the stored features (the other kinds kept)."""
    path = md.path / "features.h5"

    def fill(f):
        if kind in f:
            del f[kind]
        for name in names:
            a = store.get(name)
            size = a["image_size"] if "image_size" in a else None
            MapDir.put_feature_arrays(f, kind, name, a["keypoints"], a["scores"], a["descriptors"], size)

    _atomic_h5(path, fill, keep_from=path)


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
    """depth.h5: `load(record) -> (H, W) float32` for each database record, one image at a time into the
    staging store (resumable: a killed build redoes at most one image), then packed into depth.h5."""
    from tqdm import tqdm

    store = md.staging("map/depth")
    for rec in tqdm(records, desc="depth maps", unit="img"):
        if not store.has(rec.name):
            store.put(rec.name, depth=np.asarray(load(rec), np.float32).astype(dtype))
    pack_arrays(md, "depth.h5", [r.name for r in records], store, "depth")
