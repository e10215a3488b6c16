"""`semloc export-map MAP out=FILE.ply`: the dense semantic point cloud for other viewers.

The file is a binary little-endian PLY with x, y, z (float32), red, green, blue (uchar, the Cityscapes
palette of the point's class: core.labels.colorize) and label (uchar, the train id): MeshLab, CloudCompare
and open3d show the colours, CloudCompare also offers `label` as a scalar field. MAP/points.ply itself
stays semloc's format (core.io.mapdir), with the visibility statistics the localizer needs.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from semloc.core.io import files
from semloc.core.io.mapdir import SemanticPoints
from semloc.core.labels import NAMES, colorize

COLOURED_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                           ("blue", "u1"), ("label", "u1")])


def write_coloured_ply(points: SemanticPoints, path: str | Path) -> Path:
    """Write `points` as a coloured PLY (module doc), under a temporary name, then renamed."""
    path = Path(path)
    arr = np.zeros(len(points), COLOURED_DTYPE)
    arr["x"], arr["y"], arr["z"] = np.asarray(points.xyz, np.float64).T
    rgb = colorize(points.labels)
    arr["red"], arr["green"], arr["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    arr["label"] = points.labels
    header = ["ply", "format binary_little_endian 1.0", "comment semloc dense semantic map, Cityscapes palette",
              "comment label: Cityscapes train id (" + ", ".join(f"{i} {n}" for i, n in enumerate(NAMES)) + ", 255 void)",
              f"element vertex {len(arr)}"]
    header += [f"property {'float' if COLOURED_DTYPE[n].kind == 'f' else 'uchar'} {n}" for n in COLOURED_DTYPE.names]
    header.append("end_header")
    files.write_bytes(path, ("\n".join(header) + "\n").encode() + arr.tobytes())
    return path
