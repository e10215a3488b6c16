"""Reading and writing COLMAP sparse models (cameras, images, points3D; text and binary formats).

This module owns the on-disk format (documented at colmap.github.io/format.html); it does not need
pycolmap, whose model classes change between releases. Tests check that pycolmap reads what it writes.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from semloc.core.errors import DatasetError, parsing, text_lines
from semloc.core.io import files
from semloc.core.types import CAMERA_MODELS, Camera, Pose

#: COLMAP's model ids and parameter counts (all models, so that any file can be parsed).
MODEL_IDS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5), 4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12), 11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
}
MODEL_NAMES = {name: (mid, n) for mid, (name, n) in MODEL_IDS.items()}


@dataclass
class ColmapImage:
    name: str
    camera_id: int
    cam_from_world: Pose
    points2d: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))       # (N, 2) pixels
    point3d_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (N,), -1 = none


@dataclass
class ColmapModel:
    """A sparse model. Points are arrays: ids (M,), xyz (M, 3), rgb (M, 3) uint8, error (M,),
    tracks: list of (K, 2) int arrays of (image_id, point2D index)."""

    cameras: dict[int, Camera]
    images: dict[int, ColmapImage]
    point_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tracks: list[np.ndarray] = field(default_factory=list)

    def image_by_name(self) -> dict[str, int]:
        return {im.name: iid for iid, im in self.images.items()}


def shared_cameras(cams: list[Camera]) -> tuple[list[int], dict[int, Camera]]:
    """COLMAP camera ids (1-based) for a list of cameras, equal cameras sharing one id: (ids, {id: camera})."""
    ids: dict[tuple, int] = {}
    out, by_id = [], {}
    for c in cams:
        cid = ids.setdefault((c.model, c.width, c.height, tuple(c.params)), len(ids) + 1)
        by_id.setdefault(cid, c)
        out.append(cid)
    return out, by_id


def _camera(cid: int, model: str, width: int, height: int, params, where: str) -> Camera:
    if model not in CAMERA_MODELS:
        raise DatasetError(
            f"{where}: camera {cid} uses model {model}, which semloc cannot use; supported: {sorted(CAMERA_MODELS)}. "
            "Undistort the images first (colmap image_undistorter) and use the undistorted model."
        )
    try:
        return Camera(model, width, height, np.asarray(params, float))
    except ValueError as exc:
        raise DatasetError(f"{where}: camera {cid}: {exc}") from None


#: Image and camera ids are 32-bit in the binary format (read and written as int32 here).
MAX_ID = 2**31 - 1


def _id(token, what: str, lo: int = 0, hi: int = MAX_ID) -> int:
    v = int(token)
    if not lo <= v <= hi:
        raise ValueError(f"{what} {v} is outside [{lo}, {hi}]")
    return v


def _ints(tokens, what: str, lo: int, hi: int) -> np.ndarray:
    arr = np.array(tokens, np.int64).reshape(-1)
    bad = (arr < lo) | (arr > hi)
    if bad.any():
        raise ValueError(f"{what} {int(arr[bad][0])} is outside [{lo}, {hi}]")
    return arr


def _finite(values, what: str) -> np.ndarray:
    arr = np.asarray(values, float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr[~np.isfinite(arr)][0]}")
    return arr


def _first_nonfinite(rows: list) -> int | None:
    """Index of the first row of numbers (a list of equal-length tuples) with a NaN or inf."""
    bad = np.flatnonzero(~np.isfinite(np.array(rows, float).reshape(len(rows), -1)).all(1)) if rows else []
    return int(bad[0]) if len(bad) else None


def _first_bad_row(rows: list[np.ndarray], ok) -> int | None:
    """Index of the first of `rows` (arrays of any length) with an element failing `ok(flat array)`,
    checked in one vectorized pass (a model has millions of points)."""
    if not rows:
        return None
    flat = np.concatenate([r.reshape(-1) for r in rows])
    bad = np.flatnonzero(~ok(flat))
    if not len(bad):
        return None
    return int(np.searchsorted(np.cumsum([r.size for r in rows]), bad[0], side="right"))


def _check_refs(model: "ColmapModel", where: dict[int, str]) -> None:
    """Each image names a camera of the model (`where[image id]` locates the image)."""
    for iid, im in model.images.items():
        if im.camera_id not in model.cameras:
            raise DatasetError(f"{where[iid]}: image {iid} ({im.name!r}) names camera {im.camera_id}, which the model "
                               f"does not define (cameras: {sorted(model.cameras)[:10]})")


# -- text ---------------------------------------------------------------------------------------------
def _lines(path: Path):
    """(line number, tokens) of the data lines of a COLMAP text file."""
    for k, line in enumerate(text_lines(path), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            yield k, line.split()


CAMERAS_TXT = "`CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`"
IMAGES_TXT = "`IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`, then a line of `X Y POINT3D_ID` triples"
POINTS3D_TXT = "`POINT3D_ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)...`"


def _read_cameras_txt(path: Path) -> dict[int, Camera]:
    cameras: dict[int, Camera] = {}
    for k, el in _lines(path):
        where = f"{path}:{k}"
        with parsing(where, CAMERAS_TXT):
            if len(el) < 4:
                raise ValueError(f"{len(el)} fields")
            cid = _id(el[0], "camera id")
            if cid in cameras:
                raise DatasetError(f"{where}: camera {cid} is defined twice")
            cameras[cid] = _camera(cid, el[1], int(el[2]), int(el[3]), [float(x) for x in el[4:]], where)
    return cameras


def _read_images_txt(path: Path) -> tuple[dict[int, ColmapImage], dict[int, str]]:
    """Images and where each is (`path:line`). An image's POINTS2D line follows its line, empty when it
    has none; blank lines between images are skipped."""
    rows = [(k, l) for k, l in enumerate(text_lines(path), 1) if not l.lstrip().startswith("#")]
    images, where = {}, {}
    i = 0
    while i < len(rows):
        k, line = rows[i]
        if not line.strip():
            i += 1
            continue
        el = line.split()
        k_pts, pts_line = rows[i + 1] if i + 1 < len(rows) else (k, "")
        at = f"{path}:{k}"
        with parsing(at, IMAGES_TXT):
            if len(el) < 10:
                raise ValueError(f"{len(el)} fields on the image line")
            iid = _id(el[0], "image id")
            if iid in images:
                raise DatasetError(f"{at}: image {iid} is listed twice")
            pose = Pose(np.array(el[1:5], float), np.array(el[5:8], float))
            cid = _id(el[8], "camera id")
        with parsing(f"{path}:{k_pts}", IMAGES_TXT):
            pts = pts_line.split()
            if len(pts) % 3:
                raise ValueError(f"{len(pts)} numbers on the points line, not a multiple of 3")
            xy = _finite(np.stack([np.array(pts[0::3], float), np.array(pts[1::3], float)], 1), f"image {iid}'s 2D points")
            ids = _ints(pts[2::3], "POINT3D_ID", -1, 2**63 - 1)
        images[iid] = ColmapImage(" ".join(el[9:]), cid, pose, xy.reshape(-1, 2), ids)
        where[iid] = at
        i += 2
    return images, where


def _read_points3d_txt(path: Path, model: "ColmapModel") -> None:
    ids, xyz, rgb, err, tracks, lines = [], [], [], [], [], []
    k = 0
    with parsing(lambda: f"{path}:{k}", POINTS3D_TXT):   # one block for the loop: millions of lines
        for k, el in _lines(path):
            if len(el) < 8 or len(el) % 2:
                raise ValueError(f"{len(el)} fields")
            pid, c = int(el[0]), [int(x) for x in el[4:7]]
            if not 0 <= pid < 2**63 or min(c) < 0 or max(c) > 255:
                raise ValueError(f"point id {pid} must be in [0, 2^63) and colour {c} in 0..255")
            ids.append(pid)
            xyz.append([float(x) for x in el[1:4]])
            rgb.append(c)
            err.append(float(el[7]))
            tracks.append(np.array(el[8:], np.int64).reshape(-1, 2))
            lines.append(k)
    bad = _first_nonfinite(xyz)
    if bad is not None:
        raise DatasetError(f"{path}:{lines[bad]}: point {ids[bad]}'s X Y Z must be finite, got {xyz[bad]}")
    bad = _first_bad_row(tracks, lambda t: (t >= 0) & (t <= MAX_ID))
    if bad is not None:
        raise DatasetError(f"{path}:{lines[bad]}: point {ids[bad]}'s track entries must be in [0, {MAX_ID}], "
                           f"got {tracks[bad].tolist()}")
    _check_unique(ids, lambda j: f"{path}:{lines[j]}", "point")
    _set_points(model, ids, xyz, rgb, err, tracks)


def _check_unique(ids: list[int], where: Callable[[int], str], what: str) -> None:
    """No id twice; `where(index)` locates an entry for the error."""
    if len(set(ids)) != len(ids):
        seen: set[int] = set()
        for j, i in enumerate(ids):
            if i in seen:
                raise DatasetError(f"{where(j)}: {what} {i} is listed twice")
            seen.add(i)


def read_text(folder: Path) -> ColmapModel:
    """A text model (cameras.txt, images.txt, optional points3D.txt); a malformed line is a DatasetError
    naming the file and line."""
    folder = Path(folder)
    cameras = _read_cameras_txt(folder / "cameras.txt")
    images, where = _read_images_txt(folder / "images.txt")
    model = ColmapModel(cameras, images)
    _check_refs(model, where)
    p3 = folder / "points3D.txt"
    if p3.exists():
        _read_points3d_txt(p3, model)
    return model


def _set_points(model: ColmapModel, ids, xyz, rgb, err, tracks) -> None:
    model.point_ids = np.array(ids, np.int64)
    model.xyz = np.array(xyz, float).reshape(-1, 3)
    model.rgb = np.array(rgb, np.uint8).reshape(-1, 3)
    model.error = np.array(err, float)
    model.tracks = tracks


def _atomic_write(path: Path, data: str | bytes) -> None:
    files.write_bytes(path, data.encode() if isinstance(data, str) else data)


def write_text(model: ColmapModel, folder: Path) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cams = ["# Camera list: CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"]
    for cid, c in sorted(model.cameras.items()):
        cams.append(f"{cid} {c.model} {c.width} {c.height} " + " ".join(repr(float(p)) for p in c.params))
    ims = ["# Image list: IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME", "# POINTS2D[] as (X, Y, POINT3D_ID)"]
    for iid, im in sorted(model.images.items()):
        if any(ch.isspace() for ch in im.name):
            raise DatasetError(f"image name {im.name!r} has whitespace, which COLMAP's text format cannot hold; write_binary instead")
        q, t = im.cam_from_world.qvec, im.cam_from_world.tvec
        ims.append(" ".join([str(iid), *(repr(float(x)) for x in (*q, *t)), str(im.camera_id), im.name]))
        ims.append(" ".join(f"{x!r} {y!r} {int(p)}" for (x, y), p in zip(im.points2d.tolist(), im.point3d_ids)))
    pts = ["# 3D point list: POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"]
    for k, pid in enumerate(model.point_ids):
        track = " ".join(f"{int(a)} {int(b)}" for a, b in model.tracks[k])
        x, y, z = (float(c) for c in model.xyz[k])
        r, g, b = (int(c) for c in model.rgb[k])
        pts.append(f"{int(pid)} {x!r} {y!r} {z!r} {r} {g} {b} {float(model.error[k])!r} {track}".rstrip())
    _atomic_write(folder / "cameras.txt", "\n".join(cams) + "\n")
    _atomic_write(folder / "images.txt", "\n".join(ims) + "\n")
    _atomic_write(folder / "points3D.txt", "\n".join(pts) + "\n")


# -- binary -------------------------------------------------------------------------------------------
class _Reader:
    """Little-endian records of a binary file; running out of bytes is a DatasetError naming the file, the
    byte offset and the record being read. `what` is a str.format template with `args`, formatted only for
    an error: the reads run once per point of a model with millions."""

    def __init__(self, path: Path) -> None:
        self.path = path
        if not path.is_file():
            raise DatasetError(f"{path} is missing")
        self.data, self.pos = path.read_bytes(), 0
        self.structs: dict[str, struct.Struct] = {}

    def where(self, what: str, *args) -> str:
        return f"{self.path}, byte {self.pos} ({what.format(*args)})"

    def need(self, nbytes: int, what: str, *args) -> None:
        if nbytes < 0 or self.pos + nbytes > len(self.data):
            raise DatasetError(f"{self.where(what, *args)}: the file ends at byte {len(self.data)}, {nbytes} bytes "
                               "needed; it is truncated or a count before it is wrong")

    def read(self, fmt: str, what: str, *args):
        st = self.structs.get(fmt) or self.structs.setdefault(fmt, struct.Struct("<" + fmt))
        if self.pos + st.size > len(self.data):
            self.need(st.size, what, *args)
        vals = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return vals

    def string(self, what: str, *args) -> str:
        end = self.data.find(b"\x00", self.pos)
        if end < 0:
            self.need(len(self.data) + 1 - self.pos, what, *args)
        try:
            s = self.data[self.pos : end].decode()
        except UnicodeDecodeError as exc:
            raise DatasetError(f"{self.where(what, *args)}: not UTF-8 ({exc.reason})") from None
        self.pos = end + 1
        return s

    def array(self, dtype: np.dtype, count: int, what: str, *args) -> np.ndarray:
        nbytes = count * dtype.itemsize
        if nbytes < 0 or self.pos + nbytes > len(self.data):
            self.need(nbytes, what, *args)
        a = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += nbytes
        return a

    def end(self, count: int, what: str) -> None:
        if self.pos != len(self.data):
            raise DatasetError(f"{self.where('end of data')}: {len(self.data) - self.pos} bytes follow the {count} "
                               f"{what} the file declares; it is damaged or its count is wrong")


def _check(r: _Reader, ok: bool, what: str, message: str) -> None:
    if not ok:
        raise DatasetError(f"{r.where(what)}: {message}")


_POINT2D = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")])
_INT32 = np.dtype("<i4")


def _read_cameras_bin(path: Path) -> dict[int, Camera]:
    r = _Reader(path)
    cameras: dict[int, Camera] = {}
    (count,) = r.read("Q", "camera count")
    for k in range(count):
        at = r.where("camera {} of {}", k + 1, count)
        cid, mid, w, h = r.read("iiQQ", "camera {} of {}", k + 1, count)
        _check(r, cid not in cameras and cid >= 0, "camera id", f"camera id {cid} is negative or repeats")
        if mid not in MODEL_IDS:
            raise DatasetError(f"{at}: camera {cid} has unknown camera model id {mid}")
        name, n = MODEL_IDS[mid]
        cameras[cid] = _camera(cid, name, w, h, r.read("d" * n, "camera {}'s parameters", cid), at)
    r.end(count, "cameras")
    return cameras


def _read_images_bin(path: Path) -> tuple[dict[int, ColmapImage], dict[int, str]]:
    r = _Reader(path)
    images, where = {}, {}
    (count,) = r.read("Q", "image count")
    for k in range(count):
        at = r.where("image {} of {}", k + 1, count)
        iid, *qt, cid = r.read("i" + "d" * 7 + "i", "image {} of {}", k + 1, count)
        _check(r, iid not in images and iid >= 0, "image id", f"image id {iid} is negative or repeats")
        name = r.string("image {}'s name", iid)
        _check(r, bool(name), "image name", f"image {iid} has an empty name")
        (n,) = r.read("Q", "image {}'s 2D point count", iid)
        rec = r.array(_POINT2D, n, "image {}'s {} 2D points", iid, n)
        with parsing(at, "a finite pose"):
            pose = Pose(np.array(qt[:4]), np.array(qt[4:]))
        xy = np.stack([rec["x"], rec["y"]], 1)
        _check(r, bool(np.isfinite(xy).all()) and bool((rec["id"] >= -1).all()), f"image {iid}'s 2D points",
               "2D points must be finite and their POINT3D_ID -1 or a point id")
        images[iid] = ColmapImage(name, cid, pose, xy, rec["id"].astype(np.int64))
        where[iid] = at
    r.end(count, "images")
    return images, where


def _read_points3d_bin(path: Path, model: ColmapModel) -> None:
    r = _Reader(path)
    ids, xyz, rgb, err, tracks, offsets = [], [], [], [], [], []
    (count,) = r.read("Q", "point count")
    for k in range(count):
        offsets.append(r.pos)
        pid, x, y, z, cr, cg, cb, e, n = r.read("QdddBBBdQ", "point {} of {}", k + 1, count)
        tracks.append(r.array(_INT32, 2 * n, "point {}'s track of {}", pid, n).reshape(-1, 2).astype(np.int64))
        ids.append(pid)
        xyz.append((x, y, z))
        rgb.append((cr, cg, cb))
        err.append(e)
    r.end(count, "points")

    def where(k: int) -> str:
        return f"{path}, byte {offsets[k]} (point {ids[k]})"

    bad = _first_nonfinite(xyz)
    if bad is not None:
        raise DatasetError(f"{where(bad)}: X Y Z must be finite, got {list(xyz[bad])}")
    bad = _first_bad_row(tracks, lambda t: t >= 0)
    if bad is not None:
        raise DatasetError(f"{where(bad)}: track entries must be >= 0, got {tracks[bad].tolist()}")
    if ids and max(ids) >= 2**63:
        raise DatasetError(f"{where(next(k for k, i in enumerate(ids) if i >= 2**63))}: the point id does not fit int64")
    _check_unique(ids, where, "point")
    _set_points(model, ids, xyz, rgb, err, tracks)


def read_binary(folder: Path) -> ColmapModel:
    """A binary model (cameras.bin, images.bin, optional points3D.bin); a truncated or damaged file is a
    DatasetError naming the file and the byte offset."""
    folder = Path(folder)
    cameras = _read_cameras_bin(folder / "cameras.bin")
    images, where = _read_images_bin(folder / "images.bin")
    model = ColmapModel(cameras, images)
    _check_refs(model, where)
    if (folder / "points3D.bin").exists():
        _read_points3d_bin(folder / "points3D.bin", model)
    return model


def write_binary(model: ColmapModel, folder: Path) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = [struct.pack("<Q", len(model.cameras))]
    for cid, c in sorted(model.cameras.items()):
        out.append(struct.pack("<iiQQ", cid, MODEL_NAMES[c.model][0], c.width, c.height) + c.params.astype("<f8").tobytes())
    _atomic_write(folder / "cameras.bin", b"".join(out))
    out = [struct.pack("<Q", len(model.images))]
    for iid, im in sorted(model.images.items()):
        out.append(struct.pack("<i" + "d" * 7 + "i", iid, *im.cam_from_world.qvec, *im.cam_from_world.tvec, im.camera_id))
        out.append(im.name.encode() + b"\x00" + struct.pack("<Q", len(im.points2d)))
        rec = np.zeros(len(im.points2d), dtype=np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")]))
        if len(rec):
            rec["x"], rec["y"], rec["id"] = im.points2d[:, 0], im.points2d[:, 1], im.point3d_ids
        out.append(rec.tobytes())
    _atomic_write(folder / "images.bin", b"".join(out))
    out = [struct.pack("<Q", len(model.point_ids))]
    for k, pid in enumerate(model.point_ids):
        out.append(struct.pack("<QdddBBBdQ", int(pid), *model.xyz[k], *model.rgb[k], float(model.error[k]), len(model.tracks[k])))
        out.append(np.asarray(model.tracks[k], "<i4").tobytes())
    _atomic_write(folder / "points3D.bin", b"".join(out))


def read_model(folder: Path) -> ColmapModel:
    """Read a model folder in binary (preferred when both exist) or text format."""
    folder = Path(folder)
    if (folder / "cameras.bin").exists() and (folder / "images.bin").exists():
        return read_binary(folder)
    if (folder / "cameras.txt").exists() and (folder / "images.txt").exists():
        return read_text(folder)
    raise DatasetError(f"no COLMAP model in {folder}: expected cameras/images .bin or .txt files")


# -- dense workspace arrays (stereo/depth_maps/*.bin, stereo/normal_maps/*.bin) --------------------------
def read_array(path: Path) -> np.ndarray:
    """A COLMAP dense array: ASCII header `width&height&channels&`, then float32 in column-major order.
    Returns (H, W) for one channel, else (H, W, C). A damaged header or a size that disagrees with it is a
    DatasetError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path} is missing")
    data = path.read_bytes()
    parts, pos = [], 0
    for what in ("width", "height", "channels"):
        end = data.find(b"&", pos, pos + 21)   # a 20-digit number at most
        with parsing(f"{path}, byte {pos} ({what})", "a header `WIDTH&HEIGHT&CHANNELS&` of positive integers"):
            if end < 0:
                raise ValueError("no '&' after it")
            v = int(data[pos:end].decode("ascii"))
            if v <= 0:
                raise ValueError(f"{what} {v} is not positive")
        parts.append(v)
        pos = end + 1
    w, h, c = parts
    if len(data) - pos != 4 * w * h * c:
        raise DatasetError(f"{path}: the header says {w}x{h}x{c} float32 ({4 * w * h * c} bytes) but {len(data) - pos} "
                           "bytes follow it; the file is truncated or damaged")
    arr = np.frombuffer(data, "<f4", count=w * h * c, offset=pos).reshape((w, h, c), order="F")
    arr = np.transpose(arr, (1, 0, 2))
    return np.ascontiguousarray(arr[..., 0] if c == 1 else arr)


def write_array(path: Path, arr: np.ndarray) -> None:
    arr = np.asarray(arr, "<f4")
    if arr.ndim == 2:
        arr = arr[..., None]
    h, w, c = arr.shape
    body = np.transpose(arr, (1, 0, 2)).reshape(-1, order="F").tobytes()
    _atomic_write(Path(path), f"{w}&{h}&{c}&".encode() + body)
