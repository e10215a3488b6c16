"""Typed data passed between stages. Frozen dataclasses; arrays are validated and made read-only.

Conventions (COLMAP's): poses are cam_from_world (x_cam = R @ x_world + t), quaternions w x y z,
pixel coordinates with (0.5, 0.5) at the centre of the top-left pixel, camera models by COLMAP name.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from semloc.core.geometry import qvec_to_rotmat, rotation_angle_deg, rotmat_to_qvec

#: COLMAP camera models semloc handles, with their parameter names in COLMAP's order.
CAMERA_MODELS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
}


def _frozen_array(obj: object, name: str, value: object, dtype: type, shape: tuple[int | None, ...]) -> np.ndarray:
    """Convert `value` to a read-only array of `dtype` and check its shape (None = any size)."""
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{type(obj).__name__}.{name} must have shape {want}, got {arr.shape}")
    arr.setflags(write=False)
    object.__setattr__(obj, name, arr)
    return arr


@dataclass(frozen=True)
class Camera:
    """An intrinsic camera in COLMAP's parametrization.

    Attributes:
        model: COLMAP model name, one of CAMERA_MODELS.
        width, height: image size in pixels.
        params: model parameters in COLMAP's order (focal lengths and principal point in pixels).
    """

    model: str
    width: int
    height: int
    params: np.ndarray

    def __post_init__(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise ValueError(
                f"camera model {self.model!r} is not supported; use one of {sorted(CAMERA_MODELS)} "
                "(undistort the images with COLMAP's image_undistorter for other models)"
            )
        n = len(CAMERA_MODELS[self.model])
        params = _frozen_array(self, "params", self.params, np.float64, (n,))
        try:
            w, h = int(self.width), int(self.height)
        except (TypeError, ValueError, OverflowError):
            w = h = 0
        if w <= 0 or h <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        if not np.all(np.isfinite(params)) or self.focal_lengths.min() <= 0:
            raise ValueError(f"camera {self.model} has invalid params {params.tolist()}: focal lengths must be > 0 "
                             "and every parameter finite")
        # A principal point more than half an image outside the image is no real camera (a value for
        # another image size or in other units, a typo); crops and off-centre lenses keep it far closer.
        (cx, cy) = self.principal_point
        if not (-0.5 * w <= cx <= 1.5 * w and -0.5 * h <= cy <= 1.5 * h):
            raise ValueError(f"camera {self.model} {w}x{h} has its principal point ({cx:g}, {cy:g}) far outside the "
                             f"image (allowed: x in [{-0.5 * w:g}, {1.5 * w:g}], y in [{-0.5 * h:g}, {1.5 * h:g}]); "
                             "check cx, cy against the image size")

    @property
    def focal_lengths(self) -> np.ndarray:
        """(fx, fy) in pixels."""
        p = self.params
        return np.array([p[0], p[1]]) if self.model in ("PINHOLE", "OPENCV") else np.array([p[0], p[0]])

    @property
    def principal_point(self) -> np.ndarray:
        """(cx, cy) in pixels (COLMAP convention)."""
        p = self.params
        return np.array([p[2], p[3]]) if self.model in ("PINHOLE", "OPENCV") else np.array([p[1], p[2]])

    @property
    def K(self) -> np.ndarray:
        """Calibration matrix (3, 3)."""
        (fx, fy), (cx, cy) = self.focal_lengths, self.principal_point
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """OpenCV distortion coefficients (k1, k2, p1, p2); zeros for pinhole models."""
        p = self.params
        if self.model == "SIMPLE_RADIAL":
            return np.array([p[3], 0.0, 0.0, 0.0])
        if self.model == "RADIAL":
            return np.array([p[3], p[4], 0.0, 0.0])
        if self.model == "OPENCV":
            return p[4:8].copy()
        return np.zeros(4)

    @property
    def is_pinhole(self) -> bool:
        return not np.any(self.distortion)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of camera-frame points (N, 3) with z > 0 (distortion applied)."""
        pts = np.asarray(points_cam, dtype=np.float64)
        uv = pts[:, :2] / pts[:, 2:3]
        k1, k2, p1, p2 = self.distortion
        if k1 or k2 or p1 or p2:
            x, y = uv[:, 0], uv[:, 1]
            r2 = x * x + y * y
            radial = 1 + k1 * r2 + k2 * r2 * r2
            uv = np.stack(
                [x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y],
                axis=1,
            )
        return uv * self.focal_lengths + self.principal_point

    def pixel_rays(self, points2d: np.ndarray) -> np.ndarray:
        """Normalized image coordinates (N, 2) (z = 1 rays) of pixels, undistorted."""
        pts = np.asarray(points2d, dtype=np.float64).reshape(-1, 2)
        xy = (pts - self.principal_point) / self.focal_lengths
        if self.is_pinhole:
            return xy
        import cv2  # only needed for distorted models

        K = self.K.copy()
        K[:2, 2] = 0.0  # points are already centred; only the distortion is undone here
        und = cv2.undistortPoints((xy * self.focal_lengths).reshape(-1, 1, 2), K, self.distortion)
        return und.reshape(-1, 2)


@dataclass(frozen=True)
class Pose:
    """A rigid transform cam_from_world: x_cam = R @ x_world + t.

    Attributes:
        qvec: unit quaternion (w, x, y, z) of R; normalized on construction.
        tvec: translation t (3,), in map units (metres for real datasets).
    """

    qvec: np.ndarray
    tvec: np.ndarray

    def __post_init__(self) -> None:
        q = np.asarray(self.qvec, dtype=np.float64)
        n = np.linalg.norm(q) if q.shape == (4,) else 0.0
        if q.shape != (4,) or not np.isfinite(n) or n == 0:
            raise ValueError(f"Pose.qvec must be 4 finite numbers (w, x, y, z), got {self.qvec!r}")
        _frozen_array(self, "qvec", q / n, np.float64, (4,))
        t = _frozen_array(self, "tvec", self.tvec, np.float64, (3,))
        if not np.all(np.isfinite(t)):
            raise ValueError(f"Pose.tvec must be finite, got {t.tolist()}")

    @classmethod
    def identity(cls) -> "Pose":
        return cls(np.array([1.0, 0, 0, 0]), np.zeros(3))

    @classmethod
    def from_Rt(cls, R: np.ndarray, t: np.ndarray) -> "Pose":
        return cls(rotmat_to_qvec(R), np.asarray(t, dtype=np.float64).reshape(3))

    @property
    def R(self) -> np.ndarray:
        return qvec_to_rotmat(self.qvec)

    @property
    def matrix(self) -> np.ndarray:
        """(3, 4) matrix [R | t]."""
        return np.concatenate([self.R, self.tvec[:, None]], axis=1)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, -R^T t."""
        return -self.R.T @ self.tvec

    def inverse(self) -> "Pose":
        R = self.R
        return Pose.from_Rt(R.T, -R.T @ self.tvec)

    def __mul__(self, other: "Pose") -> "Pose":
        """Composition: (self * other)(x) = self(other(x))."""
        return Pose.from_Rt(self.R @ other.R, self.R @ other.tvec + self.tvec)

    def transform(self, points: np.ndarray) -> np.ndarray:
        """Apply to points (N, 3)."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.tvec

    def errors_to(self, other: "Pose") -> tuple[float, float]:
        """(position error in map units, rotation error in degrees) between two cam_from_world poses."""
        dpos = float(np.linalg.norm(self.center - other.center))
        return dpos, rotation_angle_deg(self.R @ other.R.T)


@dataclass(frozen=True)
class ImageRecord:
    """A dataset entry: an image's name relative to `images/`, its camera, and optionally its pose.

    `cam_from_world` is known for database images and, in ground truth only, for queries.
    """

    name: str
    camera: Camera
    cam_from_world: Pose | None = None
    condition: str | None = None


@dataclass(frozen=True)
class Image:
    """Pixels of one image, with its name (relative to `images/`) and camera when known.

    Attributes:
        name: relative image name, e.g. `db/0001.png`; plugins may use it for caching or lookup.
        pixels: (H, W, 3) uint8 RGB.
        camera: intrinsics, or None when not known.
    """

    name: str
    pixels: np.ndarray
    camera: Camera | None = None

    def __post_init__(self) -> None:
        px = np.asarray(self.pixels)
        if px.ndim != 3 or px.shape[2] != 3 or px.dtype != np.uint8:
            raise ValueError(f"Image {self.name!r}: pixels must be (H, W, 3) uint8 RGB, got {px.shape} {px.dtype}")
        if self.camera is not None and (self.camera.width, self.camera.height) != (px.shape[1], px.shape[0]):
            raise ValueError(
                f"Image {self.name!r} is {px.shape[1]}x{px.shape[0]} but its camera says "
                f"{self.camera.width}x{self.camera.height}: fix the intrinsics or the image"
            )

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.pixels.shape[1]), int(self.pixels.shape[0])

    def gray(self) -> np.ndarray:
        """(H, W) float32 in [0, 1] (ITU-R 601 luma)."""
        rgb = self.pixels.astype(np.float32) / 255.0
        return rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)


@dataclass(frozen=True)
class LocalFeatures:
    """Keypoints with descriptors of one image.

    Attributes:
        kind: the feature kind's label (e.g. `sift`), used to match like with like.
        keypoints: (N, 2) float32 pixel coordinates, COLMAP convention.
        scores: (N,) float32 detection scores (higher is better).
        descriptors: (N, D) float32.
        image_size: (width, height) of the image they were extracted from, or None when not recorded.
            Matchers that normalize keypoints by the image (LightGlue, SuperGlue) need it.
    """

    kind: str
    keypoints: np.ndarray
    scores: np.ndarray
    descriptors: np.ndarray
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        kp = _frozen_array(self, "keypoints", self.keypoints, np.float32, (None, 2))
        n = kp.shape[0]
        _frozen_array(self, "scores", self.scores, np.float32, (n,))
        desc = np.asarray(self.descriptors)
        if desc.ndim != 2 or desc.shape[0] != n:
            raise ValueError(f"LocalFeatures.descriptors must have shape ({n}, D), got {desc.shape}")
        _frozen_array(self, "descriptors", desc, np.float32, (n, desc.shape[1]))
        if self.image_size is not None:
            w, h = (int(v) for v in self.image_size)
            if w <= 0 or h <= 0:
                raise ValueError(f"LocalFeatures.image_size must be (width, height) > 0, got {self.image_size}")
            object.__setattr__(self, "image_size", (w, h))

    def __len__(self) -> int:
        return int(self.keypoints.shape[0])

    @property
    def dim(self) -> int:
        return int(self.descriptors.shape[1])


@dataclass(frozen=True)
class Matches:
    """Index pairs (M, 2) int64 of (query keypoint, database keypoint) and their scores (M,) float32."""

    indices: np.ndarray
    scores: np.ndarray

    def __post_init__(self) -> None:
        idx = _frozen_array(self, "indices", np.asarray(self.indices).reshape(-1, 2), np.int64, (None, 2))
        _frozen_array(self, "scores", self.scores, np.float32, (idx.shape[0],))

    def __len__(self) -> int:
        return int(self.indices.shape[0])


@dataclass(frozen=True)
class LabelMap:
    """A semantic segmentation: (H, W) uint8 Cityscapes train ids (0..18, 255 = void).

    Attributes:
        labels: the label image.
        source: what produced it (a segmenter name); `oracle` marks ground truth used as a prediction.
        oracle: True when the labels are ground truth (allowed only through a named oracle plugin).
    """

    labels: np.ndarray
    source: str = "unknown"
    oracle: bool = False

    def __post_init__(self) -> None:
        lab = np.asarray(self.labels)
        if lab.ndim != 2:
            raise ValueError(f"LabelMap.labels must have shape (H, W), got {lab.shape}")
        _frozen_array(self, "labels", lab, np.uint8, lab.shape)


@dataclass(frozen=True)
class Correspondences2D3D:
    """2D-3D matches of one query, each with a sampling weight and provenance.

    Attributes:
        points2d: (N, 2) float64 query pixels.
        points3d: (N, 3) float64 map points.
        weights: (N,) float64 non-negative weights (the solver normalizes them to probabilities).
        kind_ids: (N,) int32 index into `kinds` of each match's feature kind.
        db_ids: (N,) int32 index into `db_names` of the database image each match came from.
    """

    points2d: np.ndarray
    points3d: np.ndarray
    weights: np.ndarray
    kind_ids: np.ndarray
    db_ids: np.ndarray
    kinds: tuple[str, ...] = ()
    db_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        p2 = _frozen_array(self, "points2d", self.points2d, np.float64, (None, 2))
        n = p2.shape[0]
        _frozen_array(self, "points3d", self.points3d, np.float64, (n, 3))
        w = _frozen_array(self, "weights", self.weights, np.float64, (n,))
        if n and (not np.all(np.isfinite(w)) or w.min() < 0):
            raise ValueError("Correspondences2D3D.weights must be finite and >= 0")
        k = _frozen_array(self, "kind_ids", self.kind_ids, np.int32, (n,))
        d = _frozen_array(self, "db_ids", self.db_ids, np.int32, (n,))
        if n and (k.min() < 0 or k.max() >= len(self.kinds)):
            raise ValueError(f"kind_ids must index kinds {self.kinds}")
        if n and (d.min() < 0 or d.max() >= len(self.db_names)):
            raise ValueError(f"db_ids must index db_names (len {len(self.db_names)})")
        object.__setattr__(self, "kinds", tuple(self.kinds))
        object.__setattr__(self, "db_names", tuple(self.db_names))

    def __len__(self) -> int:
        return int(self.points2d.shape[0])

    @classmethod
    def empty(cls) -> "Correspondences2D3D":
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), np.zeros((0, 3)), z, z, z)

    def subset(self, mask: np.ndarray) -> "Correspondences2D3D":
        m = np.asarray(mask)
        return Correspondences2D3D(
            self.points2d[m], self.points3d[m], self.weights[m], self.kind_ids[m], self.db_ids[m], self.kinds, self.db_names
        )

    @classmethod
    def concatenate(cls, parts: Sequence["Correspondences2D3D"]) -> "Correspondences2D3D":
        """Merge parts, re-indexing kinds and database names into shared tables."""
        kinds: list[str] = []
        names: list[str] = []
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("p2", "p3", "w", "k", "d")}
        for part in parts:
            kmap = np.array([kinds.index(k) if k in kinds else (kinds.append(k) or len(kinds) - 1) for k in part.kinds], np.int32)
            dmap = np.array([names.index(n) if n in names else (names.append(n) or len(names) - 1) for n in part.db_names], np.int32)
            cols["p2"].append(part.points2d)
            cols["p3"].append(part.points3d)
            cols["w"].append(part.weights)
            cols["k"].append(kmap[part.kind_ids] if len(part) else np.zeros(0, np.int32))
            cols["d"].append(dmap[part.db_ids] if len(part) else np.zeros(0, np.int32))
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate(cols["p2"]).reshape(-1, 2),
            np.concatenate(cols["p3"]).reshape(-1, 3),
            np.concatenate(cols["w"]),
            np.concatenate(cols["k"]),
            np.concatenate(cols["d"]),
            tuple(kinds),
            tuple(names),
        )


@dataclass(frozen=True)
class PoseEstimate:
    """A solver's result.

    Attributes:
        cam_from_world: the estimated pose.
        inlier_mask: (N,) bool over the correspondences given to the solver.
        num_iterations: RANSAC iterations run.
        solver: name of the solver that produced it.
    """

    cam_from_world: Pose
    inlier_mask: np.ndarray
    num_iterations: int = 0
    solver: str = "unknown"

    def __post_init__(self) -> None:
        m = np.asarray(self.inlier_mask).astype(bool).reshape(-1)
        _frozen_array(self, "inlier_mask", m, bool, (m.shape[0],))

    @property
    def num_inliers(self) -> int:
        return int(self.inlier_mask.sum())


@dataclass(frozen=True)
class MapHandle:
    """A built map on disk (layout: core/io/mapdir).

    Attributes:
        path: the map directory.
        builder: name of the MapBuilder that made it.
        parts: names of the parts present (e.g. `depth`, `points`, `features/sift`).
    """

    path: Path
    builder: str
    parts: tuple[str, ...] = field(default_factory=tuple)


@dataclass
class SemanticPoints:
    """The fused map: xyz (N, 3) float64, labels (N,) uint8, visibility statistics of eq. (1)-(2)
    (core.semantic): d_min, d_max (N,) distances to the database cameras that see the point; the mean
    cone: view (N, 3) unit mean viewing direction (camera -> point), theta (N,) its half-angle in radians;
    n_obs (N,) observation count; the paper's cone: bisector (N, 3) v_m of the two extreme lines of sight,
    spread (N,) the angle between them in radians (its half-angle in eq. 2)."""

    xyz: np.ndarray
    labels: np.ndarray
    d_min: np.ndarray
    d_max: np.ndarray
    view: np.ndarray
    theta: np.ndarray
    n_obs: np.ndarray
    bisector: np.ndarray
    spread: np.ndarray

    def __len__(self) -> int:
        return len(self.xyz)

    def subset(self, idx: np.ndarray) -> "SemanticPoints":
        return SemanticPoints(self.xyz[idx], self.labels[idx], self.d_min[idx], self.d_max[idx], self.view[idx],
                              self.theta[idx], self.n_obs[idx], self.bisector[idx], self.spread[idx])
