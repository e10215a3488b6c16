"""A COLMAP model imported with held-out queries."""
from __future__ import annotations

from semloc.core.io import colmap_model
from semloc.core.io.dataset import Dataset

AACHEN = ("data", "kapture_samples", "Aachen-Day-Night")


def test_colmap_holdout_makes_queries_and_drops_the_points(shared, tmp_path):
    from semloc.cli import main

    root = shared / "data" / "sceaux_castle"
    model = root / "reconstructions_sbcv" / "colmap_example_model_txt"
    full = colmap_model.read_model(model)
    held = sorted(im.name for im in full.images.values())[3]
    assert main(["import", "colmap", f"model={model}", f"images={root / 'images'}", f"holdout=[{held}]",
                 f"out={tmp_path / 'sx'}"]) == 0
    ds = Dataset.open(tmp_path / "sx")
    assert len(ds.database) == len(full.images) - 1 and [q.name for q in ds.queries] == [held]
    want = next(im.cam_from_world for im in full.images.values() if im.name == held)
    assert ds.query_ground_truth()[held].errors_to(want)[0] < 1e-9
    assert len(colmap_model.read_model(tmp_path / "sx" / "sparse").xyz) == 0      # no point saw the query for us
