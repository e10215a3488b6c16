"""The one adapter between semloc and pycolmap. Nothing else imports pycolmap: its API changes between
releases (Rigid3d quaternions are x y z w, poses moved onto frames in 3.12), and this module absorbs that.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from semloc.core.types import Camera, Pose

logger = logging.getLogger(__name__)


def _pycolmap():
    import pycolmap

    return pycolmap


def to_pycolmap_camera(camera: Camera):
    return _pycolmap().Camera(model=camera.model, width=camera.width, height=camera.height, params=camera.params.tolist())


def pose_from_rigid3d(rigid) -> Pose:
    """semloc Pose of a pycolmap Rigid3d (whose quaternion is stored x y z w)."""
    return Pose.from_Rt(np.asarray(rigid.rotation.matrix()), np.asarray(rigid.translation).reshape(3))


def estimate_absolute_pose(
    points2d: np.ndarray,
    points3d: np.ndarray,
    camera: Camera,
    max_error: float,
    max_num_trials: int,
    min_num_trials: int,
    confidence: float,
    seed: int,
) -> tuple[Pose, np.ndarray, int] | None:
    """pycolmap's LO-RANSAC P3P + refinement: (cam_from_world, inlier mask, trials) or None."""
    pycolmap = _pycolmap()
    opts = pycolmap.AbsolutePoseEstimationOptions()
    opts.ransac.max_error = float(max_error)
    opts.ransac.max_num_trials = int(max_num_trials)
    opts.ransac.min_num_trials = int(min_num_trials)
    opts.ransac.confidence = float(confidence)
    opts.ransac.random_seed = int(seed)
    opts.ransac.num_threads = 1  # deterministic under a seed
    res = pycolmap.estimate_and_refine_absolute_pose(
        np.ascontiguousarray(points2d, dtype=np.float64),
        np.ascontiguousarray(points3d, dtype=np.float64),
        to_pycolmap_camera(camera),
        opts,
    )
    if res is None:
        return None
    mask = np.asarray(res["inlier_mask"], dtype=bool).reshape(-1)
    return pose_from_rigid3d(res["cam_from_world"]), mask, int(res.get("num_trials", 0) or 0)


def read_reconstruction(path) -> dict[str, tuple[Camera, Pose]]:
    """Cameras and cam_from_world of every registered image of a model folder, as pycolmap reads it.

    Used to check that semloc's own model writer (core.io.colmap_model) produces what COLMAP reads.
    """
    pycolmap = _pycolmap()
    rec = pycolmap.Reconstruction(str(path))
    out = {}
    for _, im in rec.images.items():
        rigid = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world  # method since 3.12
        cam = rec.cameras[im.camera_id]
        out[im.name] = (Camera(cam.model.name, cam.width, cam.height, np.asarray(cam.params)), pose_from_rigid3d(rigid))
    return out


# -- SfM -------------------------------------------------------------------------------------------------
def _sift_options(max_features: int, threads: int, max_image_size: int = 1600):
    pycolmap = _pycolmap()
    opts = pycolmap.FeatureExtractionOptions()
    opts.max_image_size = int(max_image_size)
    opts.sift.max_num_features = int(max_features)
    opts.sift.first_octave = -1          # upsampled first octave: small images still give features
    opts.sift.peak_threshold = 0.004     # COLMAP's default 0.0067 keeps few points on low-contrast images
    opts.num_threads = int(threads)
    opts.use_gpu = False
    return opts


def _extract_and_match(database: Path, image_dir: Path, names: list[str], max_features: int, threads: int,
                       pairs: list[tuple[str, str]] | None, camera: Camera | None, max_image_size: int = 1600) -> None:
    """SIFT features of `names` into a new COLMAP database, then matching (exhaustive, or the given pairs)
    with geometric verification."""
    pycolmap = _pycolmap()
    reader = pycolmap.ImageReaderOptions()
    mode = pycolmap.CameraMode.AUTO
    if camera is not None:
        reader.camera_model = camera.model
        reader.camera_params = ",".join(str(float(p)) for p in camera.params)
        mode = pycolmap.CameraMode.SINGLE
    pycolmap.extract_features(database, image_dir, image_names=names, camera_mode=mode, reader_options=reader,
                              extraction_options=_sift_options(max_features, threads, max_image_size), device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = False
    matching.num_threads = int(threads)
    if pairs is None:
        pycolmap.match_exhaustive(database, matching_options=matching, device=pycolmap.Device.cpu)
    else:
        pair_file = database.with_suffix(".pairs.txt")
        pair_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        opts = pycolmap.ImportedPairingOptions()
        opts.match_list_path = str(pair_file)
        pycolmap.match_image_pairs(database, matching_options=matching, pairing_options=opts, device=pycolmap.Device.cpu)


def pairs_from_poses(names: list[str], centers: np.ndarray, axes: np.ndarray, num: int,
                     max_angle_deg: float = 60.0) -> list[tuple[str, str]]:
    """Image pairs to match for triangulation with known poses (as hloc's pairs_from_poses): each image
    with its `num` nearest cameras whose viewing axes are within `max_angle_deg` of its own; each
    unordered pair once, in a stable order."""
    centers, axes = np.asarray(centers, float), np.asarray(axes, float)
    dist = np.linalg.norm(centers[:, None] - centers[None], axis=2)
    facing = axes @ axes.T >= np.cos(np.radians(max_angle_deg))
    dist = np.where(facing, dist, np.inf)
    np.fill_diagonal(dist, np.inf)
    out: set[tuple[int, int]] = set()
    for i in range(len(names)):
        for j in np.argsort(dist[i], kind="stable")[:num]:
            if np.isfinite(dist[i, j]):
                out.add((min(i, int(j)), max(i, int(j))))
    return [(names[i], names[j]) for i, j in sorted(out)]


def triangulate_known_poses(model, image_dir: Path, work: Path, pairs: list[tuple[str, str]] | None = None,
                            max_features: int = 4096, threads: int = 2, extra_images: list[str] = ()):
    """3D points for a model with known cameras and poses (the benchmark case): SIFT, matching of `pairs`
    (None = all pairs), and COLMAP's point triangulator with poses and intrinsics held fixed.
    `extra_images` (e.g. queries) get features in `work/database.db` with the same extractor, and are
    neither matched nor triangulated. Returns a semloc ColmapModel with points and tracks."""
    from semloc.core.io import colmap_model

    pycolmap = _pycolmap()
    work.mkdir(parents=True, exist_ok=True)
    database = work / "database.db"
    database.unlink(missing_ok=True)
    names = [im.name for _, im in sorted(model.images.items())]
    if extra_images and pairs is None:
        pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    _extract_and_match(database, image_dir, names + list(extra_images), max_features, threads, pairs, None)
    db = pycolmap.Database.open(str(database)) if hasattr(pycolmap.Database, "open") else pycolmap.Database(str(database))
    extra = set(extra_images)
    by_name = {im.name: im for im in db.read_all_images() if im.name not in extra}
    known = {im.name: (model.cameras[im.camera_id], im.cam_from_world) for im in model.images.values()}
    cams, imgs = {}, {}
    for name, dbim in by_name.items():
        cam, pose = known[name]
        cams[int(dbim.camera_id)] = cam
        camera = db.read_camera(dbim.camera_id)
        camera.model = getattr(pycolmap.CameraModelId, cam.model)
        camera.width, camera.height, camera.params = cam.width, cam.height, cam.params.tolist()
        db.update_camera(camera)
        imgs[int(dbim.image_id)] = colmap_model.ColmapImage(name, int(dbim.camera_id), pose)
    db.close()
    colmap_model.write_text(colmap_model.ColmapModel(cams, imgs), work / "known")
    rec = pycolmap.Reconstruction(str(work / "known"))
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = int(threads)
    (work / "triangulated").mkdir(exist_ok=True)
    rec = pycolmap.triangulate_points(rec, database, image_dir, work / "triangulated", options=opts)
    rec.write_text(str(work / "triangulated"))
    return colmap_model.read_text(work / "triangulated")


def incremental_sfm(image_dir: Path, names: list[str], work: Path, camera: Camera | None = None,
                    max_features: int = 4096, threads: int = 2, seed: int = 0, max_image_size: int = 1600,
                    mapper: dict | None = None):
    """Poses and points from images alone: SIFT, exhaustive matching, COLMAP's incremental mapper.
    `camera` (optional) fixes the intrinsics shared by all images. `mapper` sets options of COLMAP's
    mapper by name (e.g. {"init_max_forward_motion": 1.0, "init_min_tri_angle": 4}: COLMAP's defaults
    refuse to start from a pair of cameras moving forward, the usual case of a vehicle capture).
    Returns the largest model as a semloc ColmapModel (in COLMAP's arbitrary frame and scale)."""
    from semloc.core.errors import SemlocError
    from semloc.core.io import colmap_model

    pycolmap = _pycolmap()
    opts = pycolmap.IncrementalPipelineOptions()
    for key, value in (mapper or {}).items():
        if key.startswith("_") or not hasattr(opts.mapper, key):
            known = sorted(k for k in dir(opts.mapper) if not k.startswith("_") and not callable(getattr(opts.mapper, k)))
            raise SemlocError(f"unknown COLMAP mapper option {key!r}; options: {', '.join(known)}")
        try:
            setattr(opts.mapper, key, type(getattr(opts.mapper, key))(value))
        except (TypeError, ValueError) as exc:
            raise SemlocError(f"COLMAP mapper option {key}={value!r}: {exc}") from None
    opts.num_threads = int(threads)
    opts.random_seed = int(seed)
    if camera is not None:
        opts.ba_refine_focal_length = False
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
    work.mkdir(parents=True, exist_ok=True)
    database = work / "database.db"
    database.unlink(missing_ok=True)
    _extract_and_match(database, image_dir, names, max_features, threads, None, camera, max_image_size)
    (work / "sparse").mkdir(exist_ok=True)
    recs = pycolmap.incremental_mapping(database, image_dir, work / "sparse", options=opts)
    if not recs:
        raise SemlocError(f"incremental SfM registered no model from {len(names)} images in {image_dir}; a capture "
                          "moving straight forward needs mapper options init_max_forward_motion=1.0 and a smaller "
                          "init_min_tri_angle")
    best = max(recs.values(), key=lambda r: r.num_reg_images())
    if best.num_reg_images() < len(names):
        logger.warning("incremental SfM registered %d of %d images (largest of %d models)", best.num_reg_images(), len(names), len(recs))
    best.write_text(str(work / "sparse"))
    return colmap_model.read_text(work / "sparse")
