"""The map directory itself: map.json (format version, per part its config hash, data digest and done
flag), the parts' life cycle (begin, finish, reset, adopt from another map), the lock, and the repair of
damaged files."""
from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import h5py

from semloc.core.errors import SemlocError
from semloc.core.io import files
from semloc.core.io.mapdir import lock as lock_file
from semloc.core.io.mapdir import store
from semloc.core.io.mapdir.points import FORMAT_VERSION, ply_header
from semloc.core.io.mapdir.store import ImageStore

logger = logging.getLogger(__name__)


def config_hash(node: Any) -> str:
    """Stable hash of a (resolved) config node or plain value."""
    from omegaconf import OmegaConf

    if OmegaConf.is_config(node):
        node = OmegaConf.to_container(node, resolve=True)
    return hashlib.sha1(json.dumps(node, sort_keys=True, default=str).encode()).hexdigest()[:16]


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
                if not isinstance(self.meta, dict):
                    raise ValueError(f"a JSON {type(self.meta).__name__}, not an object")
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

            store.atomic_h5(self.path / "features.h5", fill, keep_from=self.path / "features.h5")
        else:
            for name in self.PART_FILES[part]:
                if (other.path / name).is_dir():
                    shutil.rmtree(self.path / name, ignore_errors=True)
                    shutil.copytree(other.path / name, self.path / name)
                elif (other.path / name).exists():
                    with files.atomic_path(self.path / name, ".adopt") as tmp:
                        shutil.copyfile(other.path / name, tmp)
                elif name in self.OPTIONAL_FILES:   # the other map's part did not write it: no stale copy here
                    (self.path / name).unlink(missing_ok=True)   # (mvs_raw/ stays: PatchMatch maps are reusable)
            if part == "map" and (other.path / "sfm").is_dir():
                shutil.copytree(other.path / "sfm", self.path / "sfm", dirs_exist_ok=True)
        self.meta["parts"][part] = dict(theirs)
        self._save()
        return True

    def _flock(self, shared: bool, advice: str):
        return lock_file.flock(self.path, shared, advice)

    @contextmanager
    def lock(self) -> Iterator[None]:
        """One writer at a time, and no reader while it writes: an exclusive lock on MAP/.lock
        (fcntl.flock; `reading` takes it shared). The kernel releases it when the process ends, however it
        ends, so a killed build never leaves the map locked."""
        import socket

        fh = self._flock(False, "wait until it finishes, or build into another map_dir")
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(f"semloc pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
            fh.flush()
            self._load()        # what the previous writer left, not what was read before the lock
            yield
        finally:
            lock_file.HELD.discard(fh.fileno())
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
            lock_file.HELD.discard(fh.fileno())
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
                    ply_header(path)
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
        """The data digest a part is (being) built from (core.mapping.fingerprint), None when not recorded."""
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
        files.write_bytes(self._meta_path, json.dumps(self.meta, indent=1, sort_keys=True).encode())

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

    has = staticmethod(store.has)
    put_array = staticmethod(store.put_array)
    get_array = staticmethod(store.get_array)
    put_features = staticmethod(store.put_features)
    put_feature_arrays = staticmethod(store.put_feature_arrays)
    has_features = staticmethod(store.has_features)
    get_features = staticmethod(store.get_features)
