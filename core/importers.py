"""Importers from published dataset formats to the benchmark layout (shared/DESIGN.md, "Data layout").

    kapture   (sensors.txt, rigs.txt, trajectories.txt, records_camera.txt; mapping/ and query/ parts)
    colmap    (a sparse model + its image folder; optional query list)
    images    (an image folder without poses: COLMAP's incremental SfM gives them)
    aachen    Aachen Day-Night v1.0 (3D-models/aachen_cvpr2018_db.nvm) and v1.1 (3D-models/aachen_v_1_1/,
              COLMAP), images_upright/, queries/*_time_queries_with_intrinsics.txt
    robotcar  RobotCar Seasons (3D-models/all-merged/all.nvm, intrinsics/{left,right,rear}_intrinsics.txt,
              images/<condition>/<camera>/*.jpg)
    cmu       Extended CMU Seasons, one slice (intrinsics.txt, sliceN/ground-truth-database-images-sliceN.txt,
              sliceN/test-images-sliceN.txt, sliceN/camera-poses/*.txt, sliceN/{database,query}/)

Conventions: kapture trajectories and COLMAP images.txt both store world -> camera (cam_from_world,
quaternion w x y z). A kapture rig entry is the rig -> sensor transform, so a camera's pose is
sensor_from_rig * rig_from_world. Images are linked (symlinks), never copied, when the file system allows.
"""
from __future__ import annotations

import logging
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import colmap_model, dataset, nvm
from .errors import DatasetError, parsing, text_lines
from .types import Camera, ImageRecord, Pose

logger = logging.getLogger(__name__)


def _numbered_rows(path: Path) -> list[tuple[str, list[str]]]:
    """(`path:line`, comma-separated fields) of the data lines of a kapture text file."""
    out = []
    for k, line in enumerate(text_lines(path), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            out.append((f"{path}:{k}", [x.strip() for x in line.split(",")]))
    return out


def _rows(path: Path) -> list[list[str]]:
    """The comma-separated fields of the data lines of a kapture text file."""
    return [r for _, r in _numbered_rows(path)]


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
    for where, r in _numbered_rows(path):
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
        for where, r in _numbered_rows(sensors_dir / "rigs.txt"):
            with parsing(where, KAPTURE_POSE.format("rig_id, sensor_id")):
                rigs.setdefault(r[0], {})[r[1]] = _kapture_pose(r)
    traj: dict[tuple[int, str], Pose] = {}
    if (sensors_dir / "trajectories.txt").exists():
        for where, r in _numbered_rows(sensors_dir / "trajectories.txt"):
            with parsing(where, KAPTURE_POSE.format("timestamp, device_id")):
                traj[(int(r[0]), r[1])] = _kapture_pose(r)
    out = []
    for where, r in _numbered_rows(sensors_dir / "records_camera.txt"):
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


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists() or dst.is_symlink():
        dst.unlink()
    try:
        os.symlink(src.resolve(), dst)
    except OSError:
        shutil.copyfile(src, dst)


def write_layout(out: Path, database: list[tuple[str, Path, Camera, Pose]], queries: list[tuple[str, Path, Camera, Pose | None]],
                 conditions: dict[str, str] | None = None, model: colmap_model.ColmapModel | None = None,
                 benchmark: str | None = None, source: str | Path = "the input") -> Path:
    """The benchmark layout from (name, image file, camera, pose) lists; query poses (when given) become
    the ground truth. An existing sparse model (with points) may replace the pose-only one. `benchmark`
    (aachen, robotcar, cmu) goes to DATASET/benchmark.txt: evaluation scores its conditions as it does.
    `source` (the imported folder) starts the error messages."""
    out = Path(out)
    names = [n for n, *_ in database] + [n for n, *_ in queries]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise DatasetError(f"{source}: image names repeat within or between the database and the queries "
                           f"({dup[:3]}); remove the repeated entries, or import the two parts with prefixes")
    for name, src, *_ in (*database, *queries):
        if not Path(src).is_file():
            raise DatasetError(f"image {src} is missing")
        _link(Path(src), out / "images" / name)
    if model is None:
        cids, cameras = colmap_model.shared_cameras([cam for _, _, cam, _ in database])
        images = {k: colmap_model.ColmapImage(name, cid, pose) for k, ((name, _, _, pose), cid) in enumerate(zip(database, cids), 1)}
        model = colmap_model.ColmapModel(cameras, images)
    colmap_model.write_text(model, out / "sparse")
    dataset.write_queries(out / dataset.QUERIES, [ImageRecord(n, c) for n, _, c, _ in queries])
    gt = {n: p for n, _, _, p in queries if p is not None}
    if gt:
        dataset.write_poses(out / dataset.GROUND_TRUTH, gt)
    if conditions:
        dataset.write_conditions(out / dataset.CONDITIONS, conditions)
    if benchmark:
        dataset.write_benchmark(out, benchmark)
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


def import_colmap(model_dir: str | Path, images: str | Path, out: str | Path,
                  queries: list[ImageRecord] | None = None, holdout: list[str] | None = None) -> Path:
    """A COLMAP sparse model (text or binary, points kept) and its image folder as the database.
    `holdout`: names of model images that become queries instead, their model poses the ground truth
    (a held-out or leave-one-out check); the model's points are then dropped, since they were
    triangulated with the held-out images' help (map=mvs triangulates the database's own)."""
    model = colmap_model.read_model(Path(model_dir))
    posed = [(im.name, Path(images) / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    db, held = _split_holdout(posed, holdout, model_dir)
    qs = [(q.name, Path(images) / q.name, q.camera, None) for q in (queries or [])] + held
    return write_layout(Path(out), db, qs, model=None if held else model, source=model_dir)


def _split_holdout(posed: list[tuple], holdout: list[str] | None, source) -> tuple[list[tuple], list[tuple]]:
    """(database, held-out queries with their poses as ground truth) of posed images."""
    holdout = [str(h) for h in (holdout or [])]
    unknown = sorted(set(holdout) - {p[0] for p in posed})
    if unknown:
        raise DatasetError(f"{source}: holdout names {unknown[:3]} are not images of the model; use names as the model "
                           f"writes them, e.g. {posed[0][0] if posed else '(no images)'}")
    db = [p for p in posed if p[0] not in holdout]
    if holdout and len(db) < 2:
        raise DatasetError(f"{source}: holding out {len(holdout)} of {len(posed)} images leaves fewer than 2 for the database")
    return db, [p for p in posed if p[0] in holdout]


def read_imc_calibration(path: Path, image: Path) -> tuple[Camera, Pose]:
    """One Image Matching Challenge ground-truth file (calibration_<image>.h5: K 3x3, R 3x3, T 3, x_cam =
    R X + T; scale arbitrary) as a PINHOLE camera of the image's size and its cam_from_world."""
    import h5py

    with h5py.File(path, "r") as f:
        missing = [k for k in ("K", "R", "T") if k not in f]
        if missing:
            raise DatasetError(f"{path}: no {', '.join(missing)} dataset; an IMC calibration file holds K, R and T")
        K, R, T = np.asarray(f["K"][()], float), np.asarray(f["R"][()], float), np.asarray(f["T"][()], float).ravel()
    w, h = _image_size(image)
    return Camera("PINHOLE", w, h, [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]), Pose.from_Rt(R, T)


def read_imc(calibration: str | Path, images: str | Path) -> list[tuple[str, Path, Camera, Pose]]:
    """(name, file, camera, cam_from_world) of every image of `images` with an Image Matching Challenge
    calibration file calibration_<image stem>.h5 in `calibration`."""
    calibration, images = Path(calibration), Path(images)
    files = sorted(calibration.glob("calibration_*.h5"))
    if not files:
        raise DatasetError(f"{calibration} holds no calibration_<image>.h5 files (the IMC ground-truth layout)")
    stems = {Path(n).stem: n for n in _image_files(images)}
    posed = []
    for f in files:
        stem = f.stem[len("calibration_"):]
        if stem not in stems:
            raise DatasetError(f"{f.name}: no image {stem}.* in {images}")
        posed.append((stems[stem], images / stems[stem], *read_imc_calibration(f, images / stems[stem])))
    return posed


def import_imc(calibration: str | Path, images: str | Path, out: str | Path, holdout: list[str] | None = None) -> Path:
    """Photos with Image Matching Challenge ground truth (a folder of calibration_<image name>.h5, e.g.
    hloc's Sacre Coeur): every image with a calibration file joins the database at its pose; `holdout`
    names become queries with their poses as ground truth (import_colmap's holdout)."""
    db, held = _split_holdout(read_imc(calibration, images), holdout, calibration)
    logger.info("imc: %d database images, %d held out", len(db), len(held))
    return write_layout(Path(out), db, held, source=calibration)


IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


def _image_files(root: Path) -> list[str]:
    if not root.is_dir():
        raise DatasetError(f"image folder {root} is missing")
    names = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not names:
        raise DatasetError(f"{root} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    return names


def parse_camera(text: str) -> Camera:
    """A camera from COLMAP's cameras.txt line without the id: "MODEL WIDTH HEIGHT PARAMS..."."""
    parts = str(text).replace(",", " ").split()
    try:
        return Camera(parts[0], int(parts[1]), int(parts[2]), [float(x) for x in parts[3:]])
    except (IndexError, ValueError) as exc:
        raise DatasetError(f"camera {text!r}: {exc}; write it as in COLMAP's cameras.txt without the id, "
                           "e.g. 'PINHOLE 640 480 500 500 320 240'") from None


def import_images(images: str | Path, out: str | Path, camera: Camera | None = None, query: str | Path | None = None,
                  prefix: tuple[str, str] = ("", ""), work: str | Path | None = None, **sfm) -> Path:
    """Database images with unknown poses: COLMAP's incremental SfM (core.colmap.incremental_sfm, `sfm`
    are its options) gives poses and points, and the registered images become the database. Images it
    cannot register are left out (logged). `query` images get the database camera when the model has one
    camera of their size; otherwise write their intrinsics into queries_with_intrinsics.txt."""
    from . import colmap

    images, out = Path(images), Path(out)
    names = _image_files(images)
    work = Path(work) if work is not None else out.with_name(f".{out.name}.sfm")
    model = colmap.incremental_sfm(images, names, work, camera=camera, **sfm)
    left = sorted(set(names) - {im.name for im in model.images.values()})
    if left:
        logger.warning("SfM left %d of %d images unregistered (not in the database): %s", len(left), len(names), ", ".join(left[:10]))
    db = [(prefix[0] + im.name, images / im.name, model.cameras[im.camera_id], im.cam_from_world)
          for _, im in sorted(model.images.items())]
    for im in model.images.values():
        im.name = prefix[0] + im.name
    qs = []
    if query is not None:
        query = Path(query)
        for name in _image_files(query):
            w, h = _image_size(query / name)
            same = [c for c in model.cameras.values() if (c.width, c.height) == (w, h)]
            if len(model.cameras) != 1 or not same:
                raise DatasetError(f"query {name} ({w}x{h}): no single database camera of its size to lend it; import "
                                   "without query= and write queries_with_intrinsics.txt yourself")
            qs.append((prefix[1] + name, query / name, same[0], None))
    logger.info("images: %d of %d registered by SfM, %d queries; COLMAP database and model kept in %s", len(db), len(names),
                len(qs), work)
    return write_layout(out, db, qs, model=model, source=images)


# -- the benchmarks of visuallocalization.net ---------------------------------------------------------------
def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot read image {path} (needed for its size: give an intrinsics file instead)")
    return img.shape[1], img.shape[0]


def _condition_queries(lists: list[Path]) -> tuple[list[ImageRecord], dict[str, str]]:
    """Queries of `<condition>_time_queries_with_intrinsics.txt` lists, with their condition."""
    queries, conditions = [], {}
    for lst in lists:
        cond = lst.name.split("_time_queries")[0]
        for q in dataset.read_queries(lst):
            queries.append(q)
            conditions[q.name] = cond
    return queries, conditions


def import_aachen(root: str | Path, out: str | Path, version: str = "auto", nvm_model: int = 0) -> Path:
    """Aachen Day-Night as published: v1.0's NVM database model (intrinsics from
    3D-models/database_intrinsics.txt when present, else the NVM's focal and distortion with the image's
    size) or v1.1's COLMAP model; images from images_upright/; queries (with their intrinsics and their
    condition, day or night) from queries/*_time_queries_with_intrinsics.txt. Names stay the dataset's
    (db/1045.jpg, query/night/nexus5x/IMG_....jpg); `submission=aachen` writes the basenames the
    benchmark wants."""
    root = Path(root)
    images = root / "images_upright"
    v11, v10 = root / "3D-models" / "aachen_v_1_1", root / "3D-models" / "aachen_cvpr2018_db.nvm"
    if version == "auto":
        version = "1.1" if v11.is_dir() else "1.0"
    if version == "1.1":
        if not v11.is_dir():
            raise DatasetError(f"{v11} is missing: Aachen v1.1 ships its COLMAP model there (aachen_v1_1.zip)")
        model = colmap_model.read_model(v11)
    elif version == "1.0":
        models = nvm.read_nvm(v10)
        if not 0 <= nvm_model < len(models):
            raise DatasetError(f"{v10} holds {len(models)} model(s); nvm_model={nvm_model} does not exist")
        if len(models) > 1:
            logger.warning("%s holds %d models; importing model %d (%d images), the others are in other frames",
                           v10, len(models), nvm_model, len(models[nvm_model].cameras))
        m = models[nvm_model]
        known = root / "3D-models" / "database_intrinsics.txt"
        if known.is_file():
            cams = {r.name: r.camera for r in dataset.read_queries(known)}
        else:
            cams = {c.name: nvm.nvm_camera(c, *_image_size(images / c.name)) for c in m.cameras}
        model = nvm.to_colmap(m, cams, source=f"{v10} (intrinsics from {known if known.is_file() else images})")
    else:
        raise DatasetError(f"unknown Aachen version {version!r}; versions: 1.0, 1.1 (or auto)")
    lists = sorted((root / "queries").glob("*_time_queries_with_intrinsics.txt"))
    if not lists:
        logger.warning("no queries/*_time_queries_with_intrinsics.txt in %s: importing the database only", root)
    queries, conditions = _condition_queries(lists)
    db = [(im.name, images / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    qs = [(q.name, images / q.name, q.camera, None) for q in queries]
    logger.info("Aachen v%s: %d database images, %d points, %d queries", version, len(db), len(model.xyz), len(qs))
    return write_layout(Path(out), db, qs, conditions, model=model, benchmark="aachen", source=root)


ROBOTCAR_CAMERAS = ("left", "right", "rear")
ROBOTCAR_REFERENCE = "overcast-reference"


def _robotcar_intrinsics(root: Path) -> dict[str, Camera]:
    """intrinsics/<camera>_intrinsics.txt: `fx V`, `fy V`, `cx V`, `cy V` lines (undistorted 1024x1024)."""
    cams = {}
    for side in ROBOTCAR_CAMERAS:
        path = root / "intrinsics" / f"{side}_intrinsics.txt"
        vals = {}
        for k, line in enumerate(text_lines(path), 1) if path.is_file() else []:
            el = line.replace(":", " ").split()
            if len(el) >= 2 and el[0].lower() in ("fx", "fy", "cx", "cy"):
                with parsing(f"{path}:{k}", "`fx V`, `fy V`, `cx V`, `cy V` lines"):
                    vals[el[0].lower()] = float(el[1])
        if not {"fx", "fy", "cx", "cy"} <= set(vals):
            raise DatasetError(f"{path}: expected fx, fy, cx, cy lines (RobotCar Seasons intrinsics/)")
        try:
            cams[side] = Camera("PINHOLE", 1024, 1024, [vals["fx"], vals["fy"], vals["cx"], vals["cy"]])
        except ValueError as exc:
            raise DatasetError(f"{path}: the {side} camera: {exc}") from None
    return cams


def import_robotcar(root: str | Path, out: str | Path) -> Path:
    """RobotCar Seasons: the overcast-reference database from the merged NVM model (names ending .png
    there are the .jpg files of images/), the three cameras' intrinsics, and every other folder of
    images/ as a query condition (images/<condition>/<camera>/*.jpg). Query poses are not published."""
    root = Path(root)
    images = root / "images"
    path = root / "3D-models" / "all-merged" / "all.nvm"
    if not path.is_file() and (root / "3D-models" / "all.nvm").is_file():
        path = root / "3D-models" / "all.nvm"
    models = nvm.read_nvm(path)
    cams = _robotcar_intrinsics(root)

    def rename(name: str) -> str:
        if not (images / name).is_file() and name.endswith(".png") and (images / name[:-4]).with_suffix(".jpg").is_file():
            return name[:-4] + ".jpg"
        return name

    def camera_of(name: str) -> Camera:
        side = Path(name).parent.name
        if side not in cams:
            raise DatasetError(f"{path}: image {name!r} is not under a {'/'.join(ROBOTCAR_CAMERAS)} folder")
        return cams[side]

    m = models[0]
    model = nvm.to_colmap(m, {c.name: camera_of(c.name) for c in m.cameras}, rename)
    qs, conditions = [], {}
    for cond in sorted(p.name for p in images.iterdir() if p.is_dir() and p.name != ROBOTCAR_REFERENCE):
        for f in sorted((images / cond).glob("*/*.jpg")):
            name = f.relative_to(images).as_posix()
            qs.append((name, f, camera_of(name), None))
            conditions[name] = cond
    db = [(im.name, images / im.name, model.cameras[im.camera_id], im.cam_from_world) for _, im in sorted(model.images.items())]
    logger.info("RobotCar Seasons: %d database images, %d points, %d queries in %d conditions",
                len(db), len(model.xyz), len(qs), len(set(conditions.values())))
    return write_layout(Path(out), db, qs, conditions, model=model, benchmark="robotcar", source=root)


CMU_IMAGE = re.compile(r"img_(\d+)_(c\d+)_(\d+)us\.jpg$")


def cmu_region(slice_n: int) -> str:
    """The benchmark's split of Extended CMU Seasons: urban (slices 2-8), suburban (9-17), park (18-25)."""
    return "urban" if slice_n <= 8 else "suburban" if slice_n <= 17 else "park"


def _cmu_poses(path: Path) -> dict[str, Pose | None]:
    """`name [qw qx qy qz cx cy cz]` lines: R rotates world to camera, c is the camera centre."""
    out: dict[str, Pose | None] = {}
    for k, line in enumerate(text_lines(path), 1):
        el = line.split()
        if not el or el[0].startswith("#"):
            continue
        if len(el) not in (1, 8):
            raise DatasetError(f"{path}:{k}: expected `name [qw qx qy qz cx cy cz]`, got {line!r}")
        if len(el) == 8:
            with parsing(f"{path}:{k}", "`name qw qx qy qz cx cy cz` with a non-zero quaternion, all finite"):
                rot = Pose(np.array(el[1:5], float), np.zeros(3))
                out[el[0]] = Pose(rot.qvec, -rot.R @ np.array(el[5:8], float))
        else:
            out[el[0]] = None
    return out


def import_cmu(root: str | Path, slice_n: int, out: str | Path) -> Path:
    """One slice of Extended CMU Seasons: database poses from the ground-truth list, the two cameras'
    OPENCV intrinsics, the slice's query list, and query ground truth from camera-poses/ where the slice
    publishes it. Every query's condition is the slice's region (urban, suburban, park)."""
    root = Path(root)
    sl = root / f"slice{slice_n}"
    cams = {r.name: r.camera for r in dataset.read_queries(root / "intrinsics.txt")}

    def camera_of(name: str) -> Camera:
        m = CMU_IMAGE.search(name)
        if not m or m.group(2) not in cams:
            raise DatasetError(f"image {name!r} does not name a camera of {root / 'intrinsics.txt'} ({sorted(cams)})")
        return cams[m.group(2)]

    db = []
    db_list = sl / f"ground-truth-database-images-slice{slice_n}.txt"
    for name, pose in _cmu_poses(db_list).items():
        if pose is None:
            raise DatasetError(f"{db_list}: database image {name!r} of slice {slice_n} has no pose")
        db.append(("database/" + name, sl / "database" / name, camera_of(name), pose))
    gt: dict[str, Pose | None] = {}
    for f in sorted((sl / "camera-poses").glob("*.txt")) if (sl / "camera-poses").is_dir() else []:
        gt.update(_cmu_poses(f))
    qnames = list(_cmu_poses(sl / f"test-images-slice{slice_n}.txt"))
    qs = [("query/" + n, sl / "query" / n, camera_of(n), gt.get(n)) for n in qnames]
    conditions = {n: cmu_region(slice_n) for n, *_ in qs}
    logger.info("Extended CMU Seasons slice %d: %d database images, %d queries (%d with ground truth)",
                slice_n, len(db), len(qs), sum(p is not None for *_, p in qs))
    return write_layout(Path(out), db, qs, conditions, benchmark="cmu", source=root)
