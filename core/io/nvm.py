"""Reading VisualSFM's NVM_V3 models (the format of Aachen Day-Night v1.0 and RobotCar Seasons).

    NVM_V3 [calibration tokens]
    <num cameras>
    <name> <focal> <qw qx qy qz> <cx cy cz> <radial k> 0        (one line per camera)
    <num points>
    <x y z> <r g b> <num obs> (<image index> <feature index> <u v>)*
    ...                                                         (further models, then 0; ply data ignored)

The quaternion rotates world to camera; (cx, cy, cz) is the camera centre, so t = -R c. Measurements
are pixel coordinates from the image's top-left corner (checked on the Sceaux VisualSFM example: 0.76 px
median reprojection error that way, 1900 px if they were centred), with the principal point at the image
centre. VisualSFM's radial model undistorts a measurement m (centred, in focal units) as m (1 + k |m|^2);
COLMAP's SIMPLE_RADIAL distorts u as u (1 + k' |u|^2), so k' = -k to first order: kapture's NVM import
makes the same choice, and the excerpt's kapture and NVM versions agree on it.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from semloc.core.errors import DatasetError, parsing, text_lines
from semloc.core.io.colmap_model import ColmapImage, ColmapModel, shared_cameras
from semloc.core.types import Camera, Pose

logger = logging.getLogger(__name__)


@dataclass
class NvmCamera:
    name: str
    focal: float
    cam_from_world: Pose
    radial: float           # VisualSFM's undistortion coefficient


@dataclass
class NvmModel:
    cameras: list[NvmCamera]
    xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    # per point: (K, 2) int (camera index, feature index) and (K, 2) float pixel measurements
    tracks: list[np.ndarray] = field(default_factory=list)
    measurements: list[np.ndarray] = field(default_factory=list)


NVM_LAYOUT = "the NVM_V3 layout (module docstring of semloc.core.io.nvm)"


class _Lines:
    """The non-blank lines of an NVM file as token lists, with their line numbers for errors."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows = [(k, line.split()) for k, line in enumerate(text_lines(path), 1) if line.split()]
        self.last = self.rows[-1][0] if self.rows else 1

    def where(self, i: int) -> str:
        """`path:line: malformed NVM` of the i-th non-blank line (the last line past the end)."""
        return f"{self.path}:{self.rows[i][0] if i < len(self.rows) else self.last}: malformed NVM"

    def count(self, i: int, what: str) -> int:
        with parsing(self.where(i), NVM_LAYOUT):
            n = int(self.rows[i][1][0])
            if n < 0:
                raise ValueError(f"{what} {n} is negative")
        return n

    def block(self, i: int, n: int, what: str, at: int) -> list[tuple[int, list[str]]]:
        """(line number, tokens) of lines i .. i + n - 1; fewer is a truncated file."""
        if i + n > len(self.rows):
            raise DatasetError(f"{self.where(len(self.rows))}: the file ends after {len(self.rows) - i} of the {n} "
                               f"{what} declared at line {self.rows[at][0]}; it is truncated")
        return self.rows[i: i + n]


def _camera_row(row: list[str]) -> NvmCamera:
    if len(row) not in (10, 11):
        raise ValueError(f"{len(row)} fields on a camera line, expected `name focal qw qx qy qz cx cy cz k 0`")
    focal, q, c, k = float(row[1]), np.array(row[2:6], float), np.array(row[6:9], float), float(row[9])
    if not (np.isfinite(focal) and focal > 0 and np.isfinite(k)):
        raise ValueError(f"camera {row[0]!r}: focal length {focal:g} must be finite and > 0, radial k {k:g} finite")
    pose = Pose(q, np.zeros(3))   # checks that q is finite and non-zero
    if not np.all(np.isfinite(c)):
        raise ValueError(f"camera {row[0]!r}: centre {c.tolist()} must be finite")
    return NvmCamera(row[0].removeprefix("./"), focal, Pose(pose.qvec, -pose.R @ c), k)


def _points(f: _Lines, rows: list[tuple[int, list[str]]], n_cams: int):
    """xyz (N, 3), rgb (N, 3) uint8, tracks and measurements of point lines; parsed line by line and
    checked in one vectorized pass at the end (Aachen's model has 1.65M points)."""
    xyz, rgb, obs, lines = [], [], [], []
    k = 0
    with parsing(lambda: f"{f.path}:{k}: malformed NVM", NVM_LAYOUT):
        for k, row in rows:
            n = int(row[6]) if len(row) > 6 else -1
            if n < 0 or len(row) != 7 + 4 * n:
                raise ValueError(f"{len(row)} fields on a point line, expected `x y z r g b n` and n `image feature u v`")
            xyz.append([float(v) for v in row[:3]])
            rgb.append([float(v) for v in row[3:6]])
            obs.append(np.array(row[7:], float).reshape(n, 4))
            lines.append(k)
    xyz_a, rgb_a = np.array(xyz, float).reshape(-1, 3), np.array(rgb, float).reshape(-1, 3)
    all_obs = np.concatenate(obs) if obs else np.zeros((0, 4))
    owner = np.repeat(np.arange(len(obs)), [len(o) for o in obs])
    img, feat, uv = all_obs[:, 0], all_obs[:, 1], all_obs[:, 2:]
    checks = [
        (~np.isfinite(xyz_a).all(1), "point coordinates must be finite"),
        (~((rgb_a >= 0) & (rgb_a <= 255)).all(1), "colour values must be in 0..255"),
        (np.bincount(owner[~np.isfinite(uv).all(1)], minlength=len(obs)) > 0, "measurements must be finite"),
        (np.bincount(owner[~((img == np.round(img)) & (img >= 0) & (img < n_cams))], minlength=len(obs)) > 0,
         f"image indices must be integers in [0, {n_cams}) (the model's cameras)"),
        (np.bincount(owner[~((feat == np.round(feat)) & (feat >= 0) & (feat < 2**31))], minlength=len(obs)) > 0,
         "feature indices must be integers >= 0"),
    ]
    for bad, message in checks:
        if bad.any():
            raise DatasetError(f"{f.path}:{lines[int(np.argmax(bad))]}: malformed NVM: {message}; expected {NVM_LAYOUT}")
    return (xyz_a, rgb_a.astype(np.uint8), [o[:, :2].astype(np.int64) for o in obs], [o[:, 2:] for o in obs])


def read_nvm(path: str | Path) -> list[NvmModel]:
    """Every model of an NVM_V3 file, in file order; a malformed line is a DatasetError naming the file
    and line (and a truncated file the line it ends at)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"NVM model {path} is missing")
    f = _Lines(path)
    if not f.rows or not f.rows[0][1][0].startswith("NVM_V3"):
        first = " ".join(f.rows[0][1]) if f.rows else "empty"
        raise DatasetError(f"{path}:1: not an NVM_V3 file (first line {first!r})")
    i, models = 1, []
    while i < len(f.rows):
        at, n_cams = i, f.count(i, "camera count")
        i += 1
        if n_cams == 0:
            break   # the terminating 0 (ply data may follow)
        cams = []
        for k, row in f.block(i, n_cams, "cameras", at):
            with parsing(f"{path}:{k}: malformed NVM", NVM_LAYOUT):
                cams.append(_camera_row(row))
        i += n_cams
        points = (np.zeros((0, 3)), np.zeros((0, 3), np.uint8), [], [])
        if i < len(f.rows):   # a file may end after its cameras (no points)
            at, n_pts = i, f.count(i, "point count")
            i += 1
            points = _points(f, f.block(i, n_pts, "points", at), n_cams)
            i += n_pts
        models.append(NvmModel(cams, *points))
    if not models:
        raise DatasetError(f"{path}:{f.last}: holds no model (its first camera count is 0)")
    return models


def to_colmap(model: NvmModel, cameras: dict[str, Camera], rename=None, source: str = "NVM model") -> ColmapModel:
    """The NVM model as a COLMAP model with `cameras[name]` as each image's intrinsics (see
    `nvm_camera` for the NVM's own). Each image's 2D points are its observed features, in feature-index
    order; `rename(name)` maps NVM image names to the names used in the dataset; `source` (the files
    read) starts the error messages."""
    rename = rename or (lambda n: n)
    missing = [c.name for c in model.cameras if c.name not in cameras]
    if missing:
        raise DatasetError(f"{source}: no intrinsics for NVM image(s) {missing[:5]}")
    cids, col_cams = shared_cameras([cameras[c.name] for c in model.cameras])
    feats: list[dict[int, np.ndarray]] = [{} for _ in model.cameras]     # per image: feature index -> pixel
    for track, meas in zip(model.tracks, model.measurements):
        for (img, feat), uv in zip(track, meas):
            feats[img].setdefault(int(feat), uv)
    index = [{f: j for j, f in enumerate(sorted(d))} for d in feats]    # 2D point order = feature index order
    point3d_ids = [np.full(len(d), -1, np.int64) for d in feats]
    col_tracks = []
    for pid, track in enumerate(model.tracks):
        rows = [(img + 1, index[img][int(feat)]) for img, feat in track]
        for img, j in rows:
            point3d_ids[img - 1][j] = pid + 1
        col_tracks.append(np.array(rows, np.int64).reshape(-1, 2))
    images = {k + 1: ColmapImage(rename(cam.name), cids[k], cam.cam_from_world,
                                 np.array([feats[k][f] for f in sorted(feats[k])], float).reshape(-1, 2), point3d_ids[k])
              for k, cam in enumerate(model.cameras)}
    out = ColmapModel(col_cams, images)
    out.point_ids = np.arange(1, len(model.xyz) + 1, dtype=np.int64)
    out.xyz, out.rgb = model.xyz.copy(), model.rgb.copy()
    out.error = np.zeros(len(model.xyz))
    out.tracks = col_tracks
    return out


def nvm_camera(cam: NvmCamera, width: int, height: int) -> Camera:
    """The NVM's own intrinsics: SIMPLE_RADIAL, principal point at the image centre, k' = -k."""
    return Camera("SIMPLE_RADIAL", width, height, [cam.focal, width / 2, height / 2, -cam.radial])
