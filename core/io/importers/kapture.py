"""kapture (sensors.txt, rigs.txt, trajectories.txt, records_camera.txt; mapping/ and query/ parts)."""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semloc.core.errors import DatasetError, parsing
from semloc.core.io.importers.layout import numbered_rows, write_layout
from semloc.core.types import Camera, Pose

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class KaptureImage:
    name: str              # image path relative to sensors/records_data
    camera: Camera
    cam_from_world: Pose | None
    timestamp: int
    sensor: str

KAPTURE_POSE = "`{}, qw, qx, qy, qz, tx, ty, tz`"

def _kapture_pose(r: list[str]) -> Pose:
    if len(r) != 9:
        raise ValueError(f"{len(r)} fields")
    return Pose(np.array(r[2:6], float), np.array(r[6:9], float))

def _kapture_cameras(path: Path) -> dict[str, Camera]:
    cams: dict[str, Camera] = {}
    for where, r in numbered_rows(path):
        if len(r) < 3 or r[2] != "camera":
            continue   # other sensors (gnss, lidar, ...)
        with parsing(where, "`sensor_id, name, camera, MODEL, WIDTH, HEIGHT, params...`"):
            if len(r) < 6:
                raise ValueError(f"{len(r)} fields")
            try:
                cams[r[0]] = Camera(r[3], int(r[4]), int(r[5]), [float(x) for x in r[6:]])
            except ValueError as exc:
                raise DatasetError(f"{where}: camera {r[0]!r}: {exc}") from None
    return cams

def read_kapture(root: str | Path) -> list[KaptureImage]:
    """Camera records of one kapture folder (the one holding sensors/), with their poses when known; a
    malformed line is a DatasetError naming the file and line."""
    sensors_dir = Path(root) / "sensors"
    cams = _kapture_cameras(sensors_dir / "sensors.txt")
    rigs: dict[str, dict[str, Pose]] = {}
    if (sensors_dir / "rigs.txt").exists():
        for where, r in numbered_rows(sensors_dir / "rigs.txt"):
            with parsing(where, KAPTURE_POSE.format("rig_id, sensor_id")):
                rigs.setdefault(r[0], {})[r[1]] = _kapture_pose(r)
    traj: dict[tuple[int, str], Pose] = {}
    if (sensors_dir / "trajectories.txt").exists():
        for where, r in numbered_rows(sensors_dir / "trajectories.txt"):
            with parsing(where, KAPTURE_POSE.format("timestamp, device_id")):
                traj[(int(r[0]), r[1])] = _kapture_pose(r)
    out = []
    for where, r in numbered_rows(sensors_dir / "records_camera.txt"):
        with parsing(where, "`timestamp, device_id, image_path`"):
            if len(r) != 3 or not r[2]:
                raise ValueError(f"{len(r)} fields")
            ts, sensor, path = int(r[0]), r[1], r[2]
        if sensor not in cams:
            raise DatasetError(f"{where}: record {path!r} names unknown camera {sensor!r}")
        pose = traj.get((ts, sensor))
        if pose is None:
            for rig, members in rigs.items():
                if sensor in members and (ts, rig) in traj:
                    with parsing(where, "rig and trajectory poses whose product is finite"):
                        pose = members[sensor] * traj[(ts, rig)]   # sensor_from_rig * rig_from_world
                    break
        out.append(KaptureImage(path, cams[sensor], pose, ts, sensor))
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
    return write_layout(Path(out), db, qs, source=mapping)
