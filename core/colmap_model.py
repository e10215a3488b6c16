"""Reading and writing COLMAP sparse models (cameras, images, points3D; text and binary formats).

This module owns the on-disk format (documented at colmap.github.io/format.html); it does not need
pycolmap, whose model classes change between releases. Tests check that pycolmap reads what it writes.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DatasetError
from .types import CAMERA_MODELS, Camera, Pose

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
    return Camera(model, width, height, np.asarray(params, float))


# -- text ---------------------------------------------------------------------------------------------
def _lines(path: Path):
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            yield line


def read_text(folder: Path) -> ColmapModel:
    folder = Path(folder)
    cameras = {}
    for line in _lines(folder / "cameras.txt"):
        el = line.split()
        cid = int(el[0])
        cameras[cid] = _camera(cid, el[1], int(el[2]), int(el[3]), [float(x) for x in el[4:]], str(folder / "cameras.txt"))
    images = {}
    raw = (folder / "images.txt").read_text().splitlines()
    rows = [l for l in raw if not l.startswith("#")]
    i = 0
    while i < len(rows):
        if not rows[i].strip():
            i += 1
            continue
        el = rows[i].split()
        pts = rows[i + 1].split() if i + 1 < len(rows) else []
        arr = np.array(pts, float).reshape(-1, 3) if pts else np.zeros((0, 3))
        images[int(el[0])] = ColmapImage(
            " ".join(el[9:]), int(el[8]), Pose(np.array(el[1:5], float), np.array(el[5:8], float)),
            arr[:, :2], arr[:, 2].astype(np.int64),
        )
        i += 2
    model = ColmapModel(cameras, images)
    p3 = folder / "points3D.txt"
    if p3.exists():
        ids, xyz, rgb, err, tracks = [], [], [], [], []
        for line in _lines(p3):
            el = line.split()
            ids.append(int(el[0]))
            xyz.append([float(x) for x in el[1:4]])
            rgb.append([int(x) for x in el[4:7]])
            err.append(float(el[7]))
            tracks.append(np.array(el[8:], np.int64).reshape(-1, 2))
        _set_points(model, ids, xyz, rgb, err, tracks)
    return model


def _set_points(model: ColmapModel, ids, xyz, rgb, err, tracks) -> None:
    model.point_ids = np.array(ids, np.int64)
    model.xyz = np.array(xyz, float).reshape(-1, 3)
    model.rgb = np.array(rgb, np.uint8).reshape(-1, 3)
    model.error = np.array(err, float)
    model.tracks = tracks


def _atomic_write(path: Path, data: str | bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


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
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def read(self, fmt: str):
        vals = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += struct.calcsize("<" + fmt)
        return vals

    def string(self) -> str:
        end = self.data.index(b"\x00", self.pos)
        s = self.data[self.pos : end].decode()
        self.pos = end + 1
        return s

    def array(self, dtype, count: int) -> np.ndarray:
        a = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += a.nbytes
        return a


def read_binary(folder: Path) -> ColmapModel:
    folder = Path(folder)
    r = _Reader((folder / "cameras.bin").read_bytes())
    cameras = {}
    for _ in range(r.read("Q")[0]):
        cid, mid, w, h = r.read("iiQQ")
        if mid not in MODEL_IDS:
            raise DatasetError(f"{folder / 'cameras.bin'}: unknown camera model id {mid}")
        name, n = MODEL_IDS[mid]
        cameras[cid] = _camera(cid, name, w, h, r.read("d" * n), str(folder / "cameras.bin"))
    r = _Reader((folder / "images.bin").read_bytes())
    images = {}
    for _ in range(r.read("Q")[0]):
        iid, *qt, cid = r.read("i" + "d" * 7 + "i")
        name = r.string()
        n = r.read("Q")[0]
        rec = np.frombuffer(r.data, dtype=np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")]), count=n, offset=r.pos)
        r.pos += rec.nbytes
        images[iid] = ColmapImage(name, cid, Pose(np.array(qt[:4]), np.array(qt[4:])),
                                  np.stack([rec["x"], rec["y"]], 1), rec["id"].astype(np.int64))
    model = ColmapModel(cameras, images)
    p3 = folder / "points3D.bin"
    if p3.exists():
        r = _Reader(p3.read_bytes())
        ids, xyz, rgb, err, tracks = [], [], [], [], []
        for _ in range(r.read("Q")[0]):
            pid, x, y, z, cr, cg, cb, e, n = r.read("QdddBBBdQ")
            ids.append(pid)
            xyz.append((x, y, z))
            rgb.append((cr, cg, cb))
            err.append(e)
            tracks.append(r.array("<i4", 2 * n).reshape(-1, 2).astype(np.int64))
        _set_points(model, ids, xyz, rgb, err, tracks)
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
    Returns (H, W) for one channel, else (H, W, C)."""
    data = Path(path).read_bytes()
    parts, pos = [], 0
    for _ in range(3):
        end = data.index(b"&", pos)
        parts.append(int(data[pos:end]))
        pos = end + 1
    w, h, c = parts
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
