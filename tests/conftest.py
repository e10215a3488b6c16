"""Shared fixtures. Tests that need ../shared find it beside the repository and fail loudly without it."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"

if os.environ.get("PYTEST_XDIST_WORKER"):   # `pytest -n 2`: one torch thread per worker, not two each on two cores
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def shared() -> Path:
    """The project's shared folder (reference vectors, small real datasets); CI lays it beside the clone."""
    if not (SHARED / "reference").is_dir() or not (SHARED / "data").is_dir():
        why = (f"{SHARED} is missing: this test needs ../shared (reference/ and data/) beside the repository; "
               "tests/README.md says what it holds and where each file comes from")
        if os.environ.get("CI"):
            pytest.fail(why)              # CI lays it beside the clone: its absence is a broken setup
        pytest.skip(why)
    return SHARED


@pytest.fixture
def fresh_registry():
    """Reload plugins after the test body changed sys.path or the environment, and again afterwards."""
    import semloc

    yield lambda: semloc.registry(reload=True)
    semloc.registry(reload=True)


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory) -> Path:
    """The tiny synthetic world (seed 0), written once per test session."""
    from semloc.core.synth.world import write_world

    return write_world("tiny", 0, tmp_path_factory.mktemp("worlds") / "tiny", progress=False)


@pytest.fixture(scope="session")
def tiny_map(tiny_world, tmp_path_factory):
    """(config, components) of the default pipeline with its map built on the tiny world."""
    import semloc
    from semloc.core import pipeline

    map_dir = tmp_path_factory.mktemp("maps") / "tiny"
    cfg = semloc.compose("localize", [f"dataset.path={tiny_world}", f"map_dir={map_dir}", "out=unused"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    return cfg, comps


def map_arrays(map_dir: Path) -> dict:
    """Every array of a finished map, by file and key: the HDF5 datasets, retrieval.npz's members, the
    point file's bytes and PatchMatch's raw maps (map=mvs), for comparing two builds array for array."""
    import h5py
    import numpy as np

    out = {}
    for name in ("features.h5", "semantics.h5", "depth.h5", "visibility.h5"):
        with h5py.File(map_dir / name, "r") as f:
            f.visititems(lambda k, v: out.__setitem__(f"{name}/{k}", v[()]) if isinstance(v, h5py.Dataset) else None)
    with np.load(map_dir / "retrieval.npz") as z:
        out.update({f"retrieval.npz/{k}": z[k] for k in z.files})
    out["points.ply"] = np.frombuffer((map_dir / "points.ply").read_bytes(), np.uint8)
    for f in sorted((map_dir / "mvs_raw").rglob("*.npz")):
        with np.load(f) as z:
            out.update({f"{f.relative_to(map_dir)}/{k}": z[k] for k in z.files})
    return out
