"""The map directory (its layout: directory.py): the one module that reads and writes it.

    MAP/map.json                  format version; per part: the hash of the config that built it, done flag
    MAP/features.h5               /<kind>/<image name>/{keypoints, scores, descriptors}
    MAP/retrieval/<label>.npz     global descriptors of the database (+ the retriever's fitted state)
    MAP/semantics.h5              /<image name> uint8 label map of each database image (segmenter output)
    MAP/depth.h5                  /<image name> z-depth (float16 or float32, 0 = unknown)
    MAP/lift_depth.h5             map=mvs lift_fill=neighbours only: /<image name> the depth keypoints lift by
    MAP/points.ply                fused semantic points: x y z label d_min d_max vx vy vz theta n_obs bx by bz spread
    MAP/visibility.h5             /<image name> int32 indices of the points each database image sees
    MAP/database.json             fingerprint of the database the map was built from (core.mapping.fingerprint)
    MAP/staging/<part>/           per-image results of an unfinished part, one .npz per image (ImageStore)
    MAP/.lock                     held (flock) by the one build-map writing the map

A part is rebuilt when its config hash or the digest of the data it reads changed. Per-image parts
resume where they stopped: each image's result is staged in its own file (temporary name, then rename),
and the finished part is packed into its HDF5 file, also written under a temporary name and renamed.
Every stored array carries an HDF5 fletcher32 checksum.
"""
from __future__ import annotations

from semloc.core.io.mapdir.clock import StageClock
from semloc.core.io.mapdir.directory import MapDir, config_hash
from semloc.core.io.mapdir.points import FORMAT_VERSION, POINT_DTYPE, POINT_FIELDS, POINTS_VERSION, read_points_ply, write_points_ply
from semloc.core.io.mapdir.store import ImageStore, h5_key, pack_arrays, pack_features, store_depths, write_semantic_points
from semloc.core.types import SemanticPoints

__all__ = ["FORMAT_VERSION", "POINTS_VERSION", "POINT_DTYPE", "POINT_FIELDS", "ImageStore", "MapDir", "SemanticPoints", "StageClock",
           "config_hash", "h5_key", "pack_arrays", "pack_features", "read_points_ply", "store_depths", "write_points_ply",
           "write_semantic_points"]
