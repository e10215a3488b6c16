"""Importers from published dataset formats to the benchmark layout (docs/dataset.md).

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

from semloc.core.io.importers import layout  # noqa: F401 (the rows the formats share)
from semloc.core.io.importers.aachen import import_aachen
from semloc.core.io.importers.cmu import (
    CMU_IMAGE,
    _cmu_poses,  # noqa: F401 (readers the fault suite drives)
    cmu_region,
    import_cmu,
)
from semloc.core.io.importers.colmap import import_colmap
from semloc.core.io.importers.images import import_images, parse_camera
from semloc.core.io.importers.imc import import_imc, read_imc, read_imc_calibration
from semloc.core.io.importers.kapture import KAPTURE_POSE, KaptureImage, import_kapture, read_kapture
from semloc.core.io.importers.layout import IMAGE_SUFFIXES, write_layout
from semloc.core.io.importers.robotcar import (
    ROBOTCAR_CAMERAS,
    ROBOTCAR_REFERENCE,
    _robotcar_intrinsics,  # noqa: F401
    import_robotcar,
)

__all__ = [
    "CMU_IMAGE", "IMAGE_SUFFIXES", "KAPTURE_POSE", "KaptureImage", "ROBOTCAR_CAMERAS", "ROBOTCAR_REFERENCE",
    "cmu_region", "import_aachen", "import_cmu", "import_colmap", "import_images", "import_imc", "import_kapture",
    "import_robotcar", "parse_camera", "read_imc", "read_imc_calibration", "read_kapture", "write_layout",
]
