"""Importers from published dataset formats to the benchmark layout (shared/DESIGN.md, "Data layout").

    kapture  (sensors.txt, rigs.txt, trajectories.txt, records_camera.txt; mapping/ and query/ parts)
    colmap   (a sparse model + its image folder; optional query list)

Conventions: kapture trajectories and COLMAP images.txt both store world -> camera (cam_from_world,
quaternion w x y z). A kapture rig entry is the rig -> sensor transform, so a camera's pose is
sensor_from_rig * rig_from_world. Images are linked (symlinks), never copied, when the file system allows.
"""
from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import colmap_model, dataset
from .errors import DatasetError
from .types import Camera, ImageRecord, Pose

logger = logging.getLogger(__name__)


def _rows(path: Path) -> list[list[str]]:
    if not path.is_file():
        raise DatasetError(f"{path} is missing")
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            out.append([x.strip() for x in line.split(",")])
    return out


@dataclass(frozen=True)
class KaptureImage:
    name: str              # image path relative to sensors/records_data
    camera: Camera
    cam_from_world: Pose | None
    timestamp: int
    sensor: str


def read_kapture(root: str | Path) -> list[KaptureImage]:
    """Camera records of one kapture folder (the one holding sensors/), with their poses when known."""
    sensors_dir = Path(root) / "sensors"
    cams = {}
    for r in _rows(sensors_dir / "sensors.txt"):
        if len(r) >= 4 and r[2] == "camera":
            model, w, h, params = r[3], int(r[4]), int(r[5]), [float(x) for x in r[6:]]
            try:
                cams[r[0]] = Camera(model, w, h, params)
            except ValueError as exc:
                raise DatasetError(f"{sensors_dir / 'sensors.txt'}: camera {r[0]!r}: {exc}") from None
    rigs: dict[str, dict[str, Pose]] = {}
    if (sensors_dir / "rigs.txt").exists():
        for r in _rows(sensors_dir / "rigs.txt"):
            rigs.setdefault(r[0], {})[r[1]] = Pose(np.array(r[2:6], float), np.array(r[6:9], float))
    traj: dict[tuple[int, str], Pose] = {}
    if (sensors_dir / "trajectories.txt").exists():
        for r in _rows(sensors_dir / "trajectories.txt"):
            traj[(int(r[0]), r[1])] = Pose(np.array(r[2:6], float), np.array(r[6:9], float))
    out = []
    for r in _rows(sensors_dir / "records_camera.txt"):
        ts, sensor, path = int(r[0]), r[1], r[2]
        if sensor not in cams:
            raise DatasetError(f"{sensors_dir / 'records_camera.txt'}: record {path!r} names unknown camera {sensor!r}")
        pose = traj.get((ts, sensor))
        if pose is None:
            for rig, members in rigs.items():
                if sensor in members and (ts, rig) in traj:
                    pose = members[sensor] * traj[(ts, rig)]   # sensor_from_rig * rig_from_world
                    break
        out.append(KaptureImage(path, cams[sensor], pose, ts, sensor))
    return out


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists() or dst.is_symlink():
        dst.unlink()
    try:
        os.symlink(src.resolve(), dst)
    except OSError:
        shutil.copyfile(src, dst)


def write_layout(out: Path, database: list[tuple[str, Path, Camera, Pose]], queries: list[tuple[str, Path, Camera, Pose | None]],
                 conditions: dict[str, str] | None = None, model: colmap_model.ColmapModel | None = None) -> Path:
    """The benchmark layout from (name, image file, camera, pose) lists; query poses (when given) become
    the ground truth. An existing sparse model (with points) may replace the pose-only one."""
    out = Path(out)
    names = [n for n, *_ in database] + [n for n, *_ in queries]
    if len(set(names)) != len(names):
        raise DatasetError("image names repeat between the database and the queries; import them with prefixes")
    for name, src, *_ in (*database, *queries):
        if not Path(src).is_file():
            raise DatasetError(f"image {src} is missing")
        _link(Path(src), out / "images" / name)
    if model is None:
        cam_ids: dict[tuple, int] = {}
        cameras, images = {}, {}
        for k, (name, _, cam, pose) in enumerate(database, 1):
            key = (cam.model, cam.width, cam.height, tuple(cam.params))
            cid = cam_ids.setdefault(key, len(cam_ids) + 1)
            cameras[cid] = cam
            images[k] = colmap_model.ColmapImage(name, cid, pose)
        model = colmap_model.ColmapModel(cameras, images)
    colmap_model.write_text(model, out / "sparse")
    dataset.write_queries(out / dataset.QUERIES, [ImageRecord(n, c) for n, _, c, _ in queries])
    gt = {n: p for n, _, _, p in queries if p is not None}
    if gt:
        dataset.write_poses(out / dataset.GROUND_TRUTH, gt)
    if conditions:
        dataset.write_conditions(out / dataset.CONDITIONS, conditions)
    return out


def import_kapture(mapping: str | Path, out: str | Path, query: str | Path | None = None,
                   prefix: tuple[str, str] = ("", "")) -> Path:
    """A kapture mapping folder (poses required) and optionally a query folder (poses, when present, are
    the ground truth) into the benchmark layout. `prefix` is prepended to database and query names."""
    mapping = Path(mapping)
    db = []
    for im in read_kapture(mapping):
        if im.cam_from_world is None:
            raise DatasetError(f"mapping image {im.name!r} ({im.sensor}, t={im.timestamp}) has no pose in trajectories.txt")
        db.append((prefix[0] + im.name, mapping / "sensors" / "records_data" / im.name, im.camera, im.cam_from_world))
    qs = []
    if query is not None:
        query = Path(query)
        qs = [(prefix[1] + im.name, query / "sensors" / "records_data" / im.name, im.camera, im.cam_from_world)
              for im in read_kapture(query)]
    logger.info("kapture: %d database images, %d queries", len(db), len(qs))
    return write_layout(Path(out), db, qs)


def import_colmap(model_dir: str | Path, images: str | Path, out: str | Path,
                  queries: list[ImageRecord] | None = None) -> Path:
    """A COLMAP sparse model (text or binary, points kept) and its image folder as the database."""
    model = colmap_model.read_model(Path(model_dir))
    db = [(im.name, Path(images) / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    qs = [(q.name, Path(images) / q.name, q.camera, None) for q in (queries or [])]
    return write_layout(Path(out), db, qs, model=model)
