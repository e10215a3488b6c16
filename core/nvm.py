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

from .colmap_model import ColmapImage, ColmapModel, shared_cameras
from .errors import DatasetError
from .types import Camera, Pose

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


def read_nvm(path: str | Path) -> list[NvmModel]:
    """Every model of an NVM_V3 file, in file order."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"NVM model {path} is missing")
    tokens = [line.split() for line in path.read_text(errors="replace").splitlines()]
    lines = [t for t in tokens if t]
    if not lines or not lines[0][0].startswith("NVM_V3"):
        raise DatasetError(f"{path} is not an NVM_V3 file (first line {' '.join(lines[0]) if lines else 'empty'!r})")
    i, models = 1, []
    try:
        while i < len(lines):
            n_cams = int(lines[i][0])
            i += 1
            if n_cams == 0:
                break   # the terminating 0 (ply data may follow)
            cams = []
            for row in lines[i: i + n_cams]:
                q, c = np.array(row[2:6], float), np.array(row[6:9], float)
                pose = Pose(q / np.linalg.norm(q), np.zeros(3))
                cams.append(NvmCamera(row[0].removeprefix("./"), float(row[1]),
                                      Pose(pose.qvec, -pose.R @ c), float(row[9])))
            i += n_cams
            n_pts = int(lines[i][0]) if i < len(lines) else 0
            i += 1
            xyz, rgb, tracks, meas = [], [], [], []
            for row in lines[i: i + n_pts]:
                k = int(row[6])
                obs = np.array(row[7: 7 + 4 * k], float).reshape(k, 4)
                xyz.append([float(v) for v in row[:3]])
                rgb.append([int(float(v)) for v in row[3:6]])
                tracks.append(obs[:, :2].astype(np.int64))
                meas.append(obs[:, 2:])
            i += n_pts
            models.append(NvmModel(cams, np.array(xyz, float).reshape(-1, 3), np.array(rgb, np.uint8).reshape(-1, 3),
                                   tracks, meas))
    except (ValueError, IndexError) as exc:
        raise DatasetError(f"{path}: malformed NVM near line {i + 1} ({exc}); expected the NVM_V3 layout") from None
    if not models:
        raise DatasetError(f"{path} holds no model")
    return models


def to_colmap(model: NvmModel, cameras: dict[str, Camera], rename=None) -> ColmapModel:
    """The NVM model as a COLMAP model with `cameras[name]` as each image's intrinsics (see
    `nvm_camera` for the NVM's own). Each image's 2D points are its observed features, in feature-index
    order; `rename(name)` maps NVM image names to the names used in the dataset."""
    rename = rename or (lambda n: n)
    missing = [c.name for c in model.cameras if c.name not in cameras]
    if missing:
        raise DatasetError(f"no intrinsics for NVM image(s) {missing[:5]}")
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
