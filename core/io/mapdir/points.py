"""MAP/points.ply: the fused semantic points (core.types.SemanticPoints) as a binary PLY whose vertex
properties are the visibility statistics (readable by open3d and MeshLab for xyz)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from semloc.core.errors import SemlocError
from semloc.core.io import files
from semloc.core.types import SemanticPoints

FORMAT_VERSION = 1   # of the map directory (map.json); the PLY's comment line names it

POINT_FIELDS = [
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "u1"), ("d_min", "<f4"), ("d_max", "<f4"),
    ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4"), ("theta", "<f4"), ("n_obs", "<u2"),
    ("bx", "<f4"), ("by", "<f4"), ("bz", "<f4"), ("spread", "<f4"),
]
#: Version of the point file's fields; part of the map part's hash, so a map with older points is rebuilt.
POINTS_VERSION = 2
POINT_DTYPE = np.dtype(POINT_FIELDS)
#: numpy type -> PLY property type of the fields
PLY_TYPES = {"<f4": "float", "u1": "uchar", "<u2": "ushort"}


def write_points_ply(path: Path, pts: SemanticPoints) -> None:
    """Binary little-endian PLY with the statistics as vertex properties (readable by open3d/meshlab for xyz)."""
    arr = np.zeros(len(pts), POINT_DTYPE)
    arr["x"], arr["y"], arr["z"] = pts.xyz.T
    arr["label"], arr["d_min"], arr["d_max"] = pts.labels, pts.d_min, pts.d_max
    arr["vx"], arr["vy"], arr["vz"] = pts.view.T
    arr["theta"], arr["n_obs"] = pts.theta, pts.n_obs
    arr["bx"], arr["by"], arr["bz"] = pts.bisector.T
    arr["spread"] = pts.spread
    types = PLY_TYPES
    header = ["ply", "format binary_little_endian 1.0", "comment semloc semantic points v%d" % FORMAT_VERSION,
              f"element vertex {len(arr)}"]
    header += [f"property {types[t]} {name}" for name, t in POINT_FIELDS] + ["end_header"]
    files.write_bytes(path, ("\n".join(header) + "\n").encode() + arr.tobytes())


def ply_header(path: Path) -> tuple[int, int]:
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
    props = [tuple(l.split()[1:]) for l in header if l.startswith("property")]
    if [p[-1] for p in props] != [f for f, _ in POINT_FIELDS]:
        raise SemlocError(f"{path}: not a semloc semantic point file (properties {[p[-1] for p in props]}); rebuild the map")
    if "format binary_little_endian 1.0" not in header or props != [(PLY_TYPES[t], f) for f, t in POINT_FIELDS]:
        raise SemlocError(f"{path}: not a semloc semantic point file (its encoding or property types differ: "
                          f"{[' '.join(p) for p in props]}); rebuild the map")
    size = path.stat().st_size
    if size - end != n * POINT_DTYPE.itemsize:
        raise SemlocError(f"{path} is truncated or damaged ({size - end} bytes of points, {n} points need "
                          f"{n * POINT_DTYPE.itemsize}); rerun `semloc build-map` (it rebuilds the map part)")
    return end, n


def read_points_ply(path: Path) -> SemanticPoints:
    end, n = ply_header(path)
    data = Path(path).read_bytes()
    arr = np.frombuffer(data, POINT_DTYPE, count=n, offset=end)
    return SemanticPoints(
        np.stack([arr["x"], arr["y"], arr["z"]], 1).astype(np.float64), arr["label"].copy(), arr["d_min"].astype(np.float64),
        arr["d_max"].astype(np.float64), np.stack([arr["vx"], arr["vy"], arr["vz"]], 1).astype(np.float64),
        arr["theta"].astype(np.float64), arr["n_obs"].astype(np.int64),
        np.stack([arr["bx"], arr["by"], arr["bz"]], 1).astype(np.float64), arr["spread"].astype(np.float64),
    )
