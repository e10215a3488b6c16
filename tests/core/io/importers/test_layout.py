"""The benchmark layout's query names and submission files (core.io.importers.layout, core.io.dataset)."""
from __future__ import annotations

import os

import pytest

from semloc.core.errors import DatasetError
from semloc.core.io import dataset
from semloc.core.types import Pose

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def test_submission_names_are_the_benchmarks(shared, tmp_path):
    """poses.txt keeps the dataset's names (query/day/nexus4/IMG_....jpg); the submission file names each
    query as its benchmark's upload page does: Aachen by file name (hloc's localize_sfm writes
    q.split('/')[-1]), RobotCar by camera/file name (prepend_camera_name)."""
    lst = shared.joinpath(*AACHEN) / "queries" / "day_time_queries_with_intrinsics.txt"
    queries = dataset.read_queries(lst)
    assert len(queries) == 4
    poses = {q.name: Pose.identity() for q in queries}
    dataset.write_submission(tmp_path / "sub.txt", poses, "aachen")
    lines = (tmp_path / "sub.txt").read_text().splitlines()
    assert [l.split()[0] for l in lines] == [os.path.basename(q.name) for q in queries]
    assert all(len(l.split()) == 8 for l in lines)
    assert dataset.submission_name("night/rear/1418235223450115.jpg", "robotcar") == "rear/1418235223450115.jpg"
    with pytest.raises(DatasetError, match="share the submission name"):
        dataset.write_submission(tmp_path / "x.txt", {"a/x.jpg": Pose.identity(), "b/x.jpg": Pose.identity()}, "aachen")
    with pytest.raises(DatasetError, match="unknown benchmark"):
        dataset.submission_name("x.jpg", "7scenes")
