"""Unweighted absolute-pose baselines: PoseLib's LO-RANSAC (Larsson, 2020) and COLMAP's (via pycolmap)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import PoseSolver
from semloc.core.io import colmap
from semloc.core.types import Camera, Pose, PoseEstimate


@dataclass(frozen=True)
class RansacConf:
    max_reproj_error: float = 12.0   # inlier threshold in pixels (hloc's default for localization)
    max_iterations: int = 10000      # RANSAC iteration cap
    min_iterations: int = 100        # iterations run before adaptive termination may stop
    success_prob: float = 0.9999     # confidence for adaptive termination
    min_inliers: int = 6             # fewer inliers than this = not localized
    seed: int = 0                    # RANSAC seed: the same seed gives the same pose

    def __post_init__(self) -> None:
        if self.max_reproj_error <= 0:
            raise ValueError("max_reproj_error must be > 0 pixels")
        if not 0 < self.success_prob < 1:
            raise ValueError("success_prob must be in (0, 1)")
        if self.min_iterations < 1 or self.max_iterations < self.min_iterations:
            raise ValueError("need 1 <= min_iterations <= max_iterations")
        if self.min_inliers < 3:
            raise ValueError("min_inliers must be >= 3 (P3P needs three points)")


def camera_dict(camera: Camera) -> dict:
    """PoseLib's camera description (COLMAP model names and parameter order)."""
    return {"model": camera.model, "width": camera.width, "height": camera.height, "params": camera.params.tolist()}


def _checked(points2d: np.ndarray, points3d: np.ndarray, weights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    p2 = np.ascontiguousarray(points2d, dtype=np.float64).reshape(-1, 2)
    p3 = np.ascontiguousarray(points3d, dtype=np.float64).reshape(-1, 3)
    if len(p2) != len(p3):
        raise ValueError(f"points2d ({len(p2)}) and points3d ({len(p3)}) must have the same length")
    if weights is not None and len(weights) != len(p2):
        raise ValueError(f"weights ({len(weights)}) must have one entry per correspondence ({len(p2)})")
    return p2, p3


class _UnweightedSolver(PoseSolver):
    """Checks the input, runs `_estimate` (pose, inlier mask, iterations) and applies min_inliers."""

    Conf = RansacConf
    name = ""

    def solve(self, points2d, points3d, camera, weights=None) -> PoseEstimate | None:
        p2, p3 = _checked(points2d, points3d, weights)
        if len(p2) < 4:
            return None
        res = self._estimate(p2, p3, camera)
        if res is None or res[1].shape[0] != len(p2) or res[1].sum() < self.conf.min_inliers:
            return None
        return PoseEstimate(res[0], res[1], res[2], self.name)

    def _estimate(self, p2: np.ndarray, p3: np.ndarray, camera: Camera) -> tuple[Pose, np.ndarray, int] | None:
        raise NotImplementedError


class PoseLibSolver(_UnweightedSolver):
    """PoseLib LO-RANSAC P3P with non-linear refinement; ignores weights (uniform sampling)."""

    name = "poselib"

    def _estimate(self, p2, p3, camera):
        import poselib

        c = self.conf
        ransac = {"max_reproj_error": c.max_reproj_error, "max_iterations": c.max_iterations,
                  "min_iterations": c.min_iterations, "success_prob": c.success_prob, "seed": c.seed}
        pose, info = poselib.estimate_absolute_pose(p2, p3, camera_dict(camera), ransac, {})
        mask = np.asarray(info.get("inliers", []), dtype=bool).reshape(-1)
        return Pose.from_Rt(np.asarray(pose.R), np.asarray(pose.t)), mask, int(info.get("iterations", 0))


class PycolmapSolver(_UnweightedSolver):
    """COLMAP's LO-RANSAC P3P + refinement through pycolmap; ignores weights."""

    name = "pycolmap"

    def _estimate(self, p2, p3, camera):
        c = self.conf
        return colmap.estimate_absolute_pose(
            p2, p3, camera, c.max_reproj_error, c.max_iterations, c.min_iterations, c.success_prob, c.seed
        )


@hookimpl
def semloc_register_solver(register):
    register("poselib", PoseLibSolver)
    register("pycolmap", PycolmapSolver)
