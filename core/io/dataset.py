"""The benchmark dataset layout (docs/dataset.md): the one module that reads and writes it.

    DATASET/images/<name>                     database and query images
    DATASET/sparse/                           COLMAP model of the database images
    DATASET/queries_with_intrinsics.txt       name MODEL W H params...
    DATASET/queries_gt.txt                    optional: name qw qx qy qz tx ty tz (cam_from_world)
    DATASET/conditions.txt                    optional: name condition
    DATASET/depth/<name>.npy                  optional: float32 (H, W) z-depth in metres, 0 = unknown
    DATASET/semantics/<name>.png              optional: uint8 Cityscapes train ids, 255 = void
    DATASET/benchmark.txt                     optional: the benchmark it was imported from (aachen | robotcar | cmu),
                                              which picks the evaluation's thresholds per condition, or `synth`
                                              (a synthetic world: the standard thresholds)
    DATASET/thresholds.txt                    optional: the scene's own thresholds (`CONDITION p1 r1 p2 r2 p3 r3`,
                                              `*` = every condition; a scene in other units than metres)

Ground truth of queries is only reachable through `query_ground_truth()`, which evaluation and named
oracle plugins call; the localizer never does.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

import cv2
import numpy as np

from semloc.core.errors import PARSE_ERRORS, DatasetError, text_lines
from semloc.core.io import colmap_model, files
from semloc.core.types import Camera, Image, ImageRecord, Pose

logger = logging.getLogger(__name__)

QUERIES = "queries_with_intrinsics.txt"
GROUND_TRUTH = "queries_gt.txt"
CONDITIONS = "conditions.txt"
BENCHMARK = "benchmark.txt"
THRESHOLDS_FILE = "thresholds.txt"


def _rows(path: Path) -> Iterable[tuple[int, list[str]]]:
    for k, line in enumerate(text_lines(path), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            yield k, line.split()


def read_queries(path: Path) -> list[ImageRecord]:
    """`name MODEL W H params...` per line (Aachen format)."""
    out = []
    for k, el in _rows(path):
        if len(el) < 5:
            raise DatasetError(f"{path}:{k}: expected `name MODEL WIDTH HEIGHT params...`, got {' '.join(el)!r}")
        try:
            cam = Camera(el[1], int(el[2]), int(el[3]), np.array(el[4:], float))
        except PARSE_ERRORS as exc:
            raise DatasetError(f"{path}:{k}: query {el[0]!r}: {exc}") from None
        out.append(ImageRecord(el[0], cam))
    return out


def read_poses(path: Path) -> dict[str, Pose]:
    """`name qw qx qy qz tx ty tz` per line (cam_from_world; visuallocalization.net format)."""
    out = {}
    for k, el in _rows(path):
        if len(el) != 8:
            raise DatasetError(f"{path}:{k}: expected `name qw qx qy qz tx ty tz`, got {' '.join(el)!r}")
        try:
            out[el[0]] = Pose(np.array(el[1:5], float), np.array(el[5:8], float))
        except PARSE_ERRORS as exc:
            raise DatasetError(f"{path}:{k}: {exc}") from None
    return out


def read_conditions(path: Path) -> dict[str, str]:
    """`name condition` per line."""
    out = {}
    for k, el in _rows(path):
        if len(el) != 2:
            raise DatasetError(f"{path}:{k}: expected `name condition`, got {' '.join(el)!r}")
        out[el[0]] = el[1]
    return out


def _atomic_text(path: Path, lines: Iterable[str]) -> None:
    files.write_text(path, "".join(f"{line}\n" for line in lines))


def write_queries(path: Path, records: Iterable[ImageRecord]) -> None:
    _atomic_text(path, (f"{r.name} {r.camera.model} {r.camera.width} {r.camera.height} "
                        + " ".join(repr(float(p)) for p in r.camera.params) for r in records))


def write_poses(path: Path, poses: Mapping[str, Pose]) -> None:
    _atomic_text(path, (f"{name} " + " ".join(repr(float(x)) for x in (*p.qvec, *p.tvec)) for name, p in poses.items()))


#: How each benchmark of visuallocalization.net names a query in a submission (hloc and the benchmark's
#: readmes): Aachen and Extended CMU Seasons by the file name alone, RobotCar Seasons by camera/file name.
SUBMISSION_FORMATS = {"aachen": 1, "cmu": 1, "robotcar": 2}


def submission_name(name: str, benchmark: str) -> str:
    """The query's name as `benchmark`'s submission page expects it (the last 1 or 2 path components)."""
    if benchmark not in SUBMISSION_FORMATS:
        raise DatasetError(f"unknown benchmark {benchmark!r} for a submission; benchmarks: {sorted(SUBMISSION_FORMATS)}")
    return "/".join(name.split("/")[-SUBMISSION_FORMATS[benchmark]:])


def write_submission(path: Path, poses: Mapping[str, Pose], benchmark: str) -> None:
    """A visuallocalization.net submission: `name qw qx qy qz tx ty tz` with the benchmark's names."""
    named = {}
    for name, p in poses.items():
        short = submission_name(name, benchmark)
        if short in named:
            raise DatasetError(f"queries {named[short][0]!r} and {name!r} share the submission name {short!r}")
        named[short] = (name, p)
    write_poses(path, {short: p for short, (_, p) in named.items()})


def write_conditions(path: Path, conditions: Mapping[str, str]) -> None:
    _atomic_text(path, (f"{n} {c}" for n, c in conditions.items()))


def condition_matches(condition: str, key: str) -> bool:
    """`condition` is `key` or one of its kinds (`night-rain`, `night_snow` are `night`s)."""
    return condition == key or condition.startswith((f"{key}-", f"{key}_"))


def write_benchmark(root: Path, benchmark: str) -> None:
    _atomic_text(Path(root) / BENCHMARK, [benchmark])


def per_image_path(root: Path, folder: str, name: str, suffix: str) -> Path:
    """DATASET/<folder>/<name with suffix>, e.g. depth/db/0001.npy for images/db/0001.png."""
    return Path(root) / folder / Path(name).with_suffix(suffix)


def write_image(path: Path, rgb: np.ndarray, jpeg_quality: int = 95) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if path.suffix.lower() in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(path.suffix, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise DatasetError(f"could not encode {path}")
    files.write_bytes(path, buf.tobytes())


def write_depth(path: Path, depth: np.ndarray) -> None:
    with files.atomic_path(path, ".tmp.npy") as tmp:
        np.save(tmp, np.asarray(depth, np.float32))


def write_labels(path: Path, labels: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", np.asarray(labels, np.uint8))
    files.write_bytes(path, buf.tobytes())


def _complete(suffix: str, data: bytes) -> bool:
    """Whether a JPEG or PNG file holds its whole image: a JPEG's end-of-image marker after its last
    start-of-scan (bytes appended after the image, as motion photos do, are allowed), a PNG's IEND chunk;
    other formats are taken as they come."""
    suffix = suffix.lower()
    if suffix not in (".jpg", ".jpeg", ".png"):
        return True
    if suffix == ".png":
        return b"IEND" in data
    sos = data.rfind(b"\xff\xda")
    return sos >= 0 and data.find(b"\xff\xd9", sos) >= 0


@dataclass
class Dataset:
    """A dataset in the benchmark layout, validated on open."""

    root: Path
    database: list[ImageRecord]
    queries: list[ImageRecord]
    conditions: dict[str, str]
    model: colmap_model.ColmapModel

    @classmethod
    def open(cls, root: str | Path | None) -> "Dataset":
        if root is None or str(root) in ("", "???"):
            raise DatasetError("no dataset given: set dataset.path=DATASET (a folder in the benchmark layout)")
        root = Path(root)
        if not root.is_dir():
            raise DatasetError(f"dataset folder {root} does not exist (set dataset.path=DATASET)")
        model = colmap_model.read_model(root / "sparse")
        conditions = read_conditions(root / CONDITIONS) if (root / CONDITIONS).exists() else {}
        database = [
            ImageRecord(im.name, model.cameras[im.camera_id], im.cam_from_world, conditions.get(im.name))
            for _, im in sorted(model.images.items())
        ]
        if not (root / QUERIES).exists():
            raise DatasetError(f"{root / QUERIES} is missing: list the queries as `name MODEL W H params...`")
        queries = [ImageRecord(q.name, q.camera, None, conditions.get(q.name)) for q in read_queries(root / QUERIES)]
        names = [r.name for r in database] + [r.name for r in queries]
        missing = [r.name for r in database if not (root / "images" / r.name).is_file()]
        if missing:
            raise DatasetError(
                f"{len(missing)} database image(s) of {root / 'sparse'} not found under {root / 'images'}, e.g. "
                f"{missing[:3]}; fix the image folder or the model"
            )
        missing_q = [r.name for r in queries if not (root / "images" / r.name).is_file()]
        if missing_q:  # a query without its image is reported as not localized; the others still run
            logger.warning("%d query image(s) not found under %s, e.g. %s", len(missing_q), root / "images", missing_q[:3])
        dup = {n for n in names if names.count(n) > 1} if len(set(names)) != len(names) else set()
        if dup:
            raise DatasetError(f"{root}: image names listed more than once by {root / 'sparse'} and {root / QUERIES} "
                               f"together (each image is listed once, as a database image or a query): {sorted(dup)[:3]}")
        return cls(root, database, queries, conditions, model)

    def record(self, name: str) -> ImageRecord:
        for r in (*self.database, *self.queries):
            if r.name == name:
                return r
        raise DatasetError(f"{name!r} is neither a database image nor a query of {self.root}")

    def image(self, name: str, camera: Camera | None = None) -> Image:
        """Pixels of an image as RGB uint8; checks its size against its camera."""
        path = self.root / "images" / name
        try:
            data = path.read_bytes()
        except OSError:
            data = b""
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
        if bgr is None:
            raise DatasetError(f"cannot read image {path}: missing or corrupt")
        if not _complete(path.suffix, data):   # OpenCV decodes a cut JPEG with a grey bottom and only warns
            raise DatasetError(f"cannot read image {path}: truncated (no end-of-image marker); copy the file again")
        camera = camera or self.record(name).camera
        try:
            return Image(name, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), camera)
        except ValueError as exc:
            raise DatasetError(str(exc)) from None

    def depth(self, name: str) -> np.ndarray | None:
        """Ground-truth or imported z-depth (H, W) float32 of a database image; None when absent."""
        path = per_image_path(self.root, "depth", name, ".npy")
        if not path.exists():
            return None
        d = np.load(path)
        if d.ndim != 2:
            raise DatasetError(f"{path}: depth must be (H, W), got {d.shape}")
        return d.astype(np.float32)

    def semantics(self, name: str) -> np.ndarray | None:
        path = per_image_path(self.root, "semantics", name, ".png")
        if not path.exists():
            return None
        lab = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if lab is None or lab.ndim != 2:
            raise DatasetError(f"{path}: not a single-channel label PNG")
        return lab

    @property
    def benchmark(self) -> str | None:
        """The benchmark the dataset was imported from (DATASET/benchmark.txt), None for any other."""
        path = self.root / BENCHMARK
        return path.read_text().strip() or None if path.exists() else None

    @property
    def thresholds(self) -> dict[str, tuple[tuple[float, float], ...]]:
        """The evaluation thresholds the dataset declares (DATASET/thresholds.txt: `CONDITION p1 r1 p2 r2 p3 r3`
        per line, position in the scene's units, rotation in degrees, `*` = every condition); {} without."""
        path = self.root / THRESHOLDS_FILE
        if not path.exists():
            return {}
        out = {}
        for i, line in enumerate(path.read_text().splitlines(), 1):
            f = line.split("#", 1)[0].split()
            if not f:
                continue
            try:
                vals = [float(x) for x in f[1:]]
            except ValueError:
                vals = []
            pairs = tuple(zip(vals[0::2], vals[1::2]))
            if not vals or len(vals) % 2 or any(v <= 0 for v in vals) or list(pairs) != sorted(pairs):
                raise DatasetError(f"{path}:{i}: expected `CONDITION p1 r1 [p2 r2 ...]`, positive, from the finest "
                                   f"threshold to the coarsest; got {line!r}")
            out[f[0]] = pairs
        return out

    def query_ground_truth(self) -> dict[str, Pose]:
        """Ground-truth poses of the queries (for evaluation and oracle plugins only)."""
        path = self.root / GROUND_TRUTH
        return read_poses(path) if path.exists() else {}
