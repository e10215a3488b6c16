"""A picture grid of one place under every condition, with its depth and labels (docs/synthetic.md)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from semloc.core.io import dataset
from semloc.core.labels import colorize
from semloc.core.synth.world import QUERY_CONDITIONS, db_camera, make_world


def render_grid(preset: str, seed: int, shot_index: int | None = None, night: str | None = None) -> np.ndarray:
    """(3 rows x 3 columns) RGB mosaic: db, day, dusk / night, snow, fog / labels, depth, blank, all from
    one database pose (each condition with its own session's dynamic objects and trees)."""
    world = make_world(preset, seed, night)
    shot = world.db[len(world.db) // 3 if shot_index is None else shot_index]
    cam = db_camera(world.preset)
    tiles, depth, labels = [], None, None
    for session in ("db", *QUERY_CONDITIONS):
        cond = world.condition(session)
        rgb, d, lab = world.renderer(session, shot.pose.center[None]).render(
            cam, shot.pose, cond, seed=0, supersample=world.preset.supersample)
        tiles.append(_caption(rgb, cond.name))
        if session == "db":
            depth, labels = d, lab
    valid = depth > 0
    scale = np.percentile(depth[valid], 95) if valid.any() else 1.0
    dvis = cv2.applyColorMap((np.clip(depth / scale, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1].copy()
    dvis[~valid] = 0
    tiles += [_caption(colorize(labels), "labels"), _caption(dvis, "depth"), np.zeros_like(tiles[0])]
    rows = [np.concatenate(tiles[i : i + 3], 1) for i in range(0, 9, 3)]
    return np.concatenate(rows, 0)


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    img = np.ascontiguousarray(img.copy())
    scale = img.shape[1] / 640
    cv2.putText(img, text, (int(8 * scale) + 1, int(30 * scale) + 1), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (int(8 * scale), int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def write_grid(preset: str, seed: int, path: str | Path, night: str | None = None) -> Path:
    path = Path(path)
    dataset.write_image(path, render_grid(preset, seed, night=night), jpeg_quality=88)
    return path
