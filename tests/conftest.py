"""Shared fixtures. Tests that need ../shared find it beside the repository and fail loudly without it."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def shared() -> Path:
    """The project's shared folder (reference vectors, small real datasets); CI lays it beside the clone."""
    if not (SHARED / "reference").is_dir() or not (SHARED / "data").is_dir():
        pytest.fail(f"{SHARED} is missing: tests need ../shared (reference/ and data/) beside the repository")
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
