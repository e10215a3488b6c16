"""The benchmark layout an importer writes (images linked, cameras, poses, queries) and the text rows the formats share."""
from __future__ import annotations

import collections
import logging
import os
import shutil
from pathlib import Path

import numpy as np

from semloc.core.errors import DatasetError, text_lines
from semloc.core.io import colmap_model, dataset
from semloc.core.types import Camera, ImageRecord, Pose

logger = logging.getLogger(__name__)


def numbered_rows(path: Path) -> list[tuple[str, list[str]]]:
    """(`path:line`, comma-separated fields) of the data lines of a kapture text file."""
    out = []
    for k, line in enumerate(text_lines(path), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            out.append((f"{path}:{k}", [x.strip() for x in line.split(",")]))
    return out

def rows(path: Path) -> list[list[str]]:
    """The comma-separated fields of the data lines of a kapture text file."""
    return [r for _, r in numbered_rows(path)]

def link(src: Path, dst: Path) -> None:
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
        link(Path(src), out / "images" / name)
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

def split_holdout(posed: list[tuple], holdout: list[str] | None, source) -> tuple[list[tuple], list[tuple]]:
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

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")

def image_files(root: Path) -> list[str]:
    if not root.is_dir():
        raise DatasetError(f"image folder {root} is missing")
    names = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not names:
        raise DatasetError(f"{root} holds no images ({', '.join(IMAGE_SUFFIXES)})")
    return names

#: the diagonal of a 35 mm film frame (36 x 24 mm): EXIF's FocalLengthIn35mmFilm is the focal length that gives
#: the photo's field of view across this diagonal
FILM_DIAGONAL_MM = float(np.hypot(36.0, 24.0))


def exif_camera(path: Path) -> Camera | None:
    """A SIMPLE_PINHOLE camera from the image's EXIF (FocalLengthIn35mmFilm, by the frame's diagonal; the
    principal point at the centre), None where the file has no such tag. Good to a few percent (Sceaux's
    Kodak: 2,865 px against COLMAP's 2,972); a calibration is better where there is one."""
    from PIL import Image as PILImage

    with PILImage.open(path) as im:
        w, h = im.size
        f35 = im.getexif().get_ifd(0x8769).get(0xA405)        # the Exif IFD's FocalLengthIn35mmFilm
    if not f35:
        return None
    f = float(f35) * float(np.hypot(w, h)) / FILM_DIAGONAL_MM
    return Camera("SIMPLE_PINHOLE", w, h, [f, w / 2, h / 2])


def query_entries(folder: Path, names: list[str], camera: Camera | None = None, listing: Path | None = None,
                  ground_truth: Path | None = None, db_cameras: list[Camera] = (), prefix: str = "") -> list[tuple]:
    """(name, image file, camera, pose or None) of query images, each camera from, in this order: its line
    of `listing` (hloc's / Aachen's queries_with_intrinsics.txt: `name MODEL W H params`), `camera` (one for
    every query), its EXIF focal length, the one database camera of its size (with a single database
    camera); else an error naming the options. `ground_truth` (`name qw qx qy qz tx ty tz`, optional)
    gives poses."""
    listed = {r.name: r.camera for r in dataset.read_queries(Path(listing))} if listing else {}
    unknown = sorted(set(listed) - set(names))
    if unknown:
        raise DatasetError(f"{listing}: queries {unknown[:3]} are not images of {folder}; name them as their paths in it")
    gt = dataset.read_poses(Path(ground_truth)) if ground_truth else {}
    out, sources = [], collections.Counter()
    for name in names:
        cam, how = listed.get(name), "listing"
        if cam is None and camera is not None:
            cam, how = camera, "query_camera"
        if cam is None:
            cam, how = exif_camera(folder / name), "EXIF"
        if cam is None:
            w, h = image_size(folder / name)
            same = [c for c in db_cameras if (c.width, c.height) == (w, h)]
            if len(db_cameras) == 1 and same:
                cam, how = same[0], "database camera"
        if cam is None:
            raise DatasetError(f"query {name}: no intrinsics (no EXIF focal length, no single database camera of its "
                               "size); give them: query_camera=\"MODEL W H PARAMS...\" (COLMAP's order) for every "
                               "query, or queries=FILE with a `name MODEL W H params...` line per query")
        sources[how] += 1
        out.append((prefix + name, folder / name, cam, gt.get(name)))
    logger.info("%d queries, intrinsics from: %s%s", len(out), ", ".join(f"{k} {v}" for k, v in sources.items()),
                f"; ground truth for {sum(p is not None for *_, p in out)}" if gt else "")
    return out


# -- the benchmarks of visuallocalization.net ---------------------------------------------------------------
def image_size(path: Path) -> tuple[int, int]:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot read image {path} (needed for its size: give an intrinsics file instead)")
    return img.shape[1], img.shape[0]

def condition_queries(lists: list[Path]) -> tuple[list[ImageRecord], dict[str, str]]:
    """Queries of `<condition>_time_queries_with_intrinsics.txt` lists, with their condition."""
    queries, conditions = [], {}
    for lst in lists:
        cond = lst.name.split("_time_queries")[0]
        for q in dataset.read_queries(lst):
            queries.append(q)
            conditions[q.name] = cond
    return queries, conditions
