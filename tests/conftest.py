"""Shared fixtures. Tests that need ../shared find it beside the repository and fail loudly without it."""
from __future__ import annotations

import os
import shutil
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
    """(config, components) of the default pipeline with its map built on the tiny world from its ground-truth
    depth and label files (asked for by name: the defaults build the map from the images)."""
    import semloc
    from semloc import pipeline

    map_dir = tmp_path_factory.mktemp("maps") / "tiny"
    cfg = semloc.compose("localize", [f"dataset.path={tiny_world}", f"map_dir={map_dir}", "out=unused", "map=depth",
                                      "segmentation=label_files"])
    comps = semloc.api.components(cfg)
    pipeline.build_map(cfg, comps)
    return cfg, comps


@pytest.fixture(scope="session")
def tiny_results(tiny_map, tmp_path_factory):
    """(config, RESULTS, {variant: [QueryResult]}): the tiny world localized once with and once without
    semantics, written as `semloc demo` writes them (RESULTS/semantic/, RESULTS/no_semantic/: poses.txt,
    results.json, segmentation/, eval.json). Read-only for the tests that share it."""
    from semloc import pipeline
    from semloc.commands import _meta, evaluate_results

    cfg, comps = tiny_map
    out = tmp_path_factory.mktemp("results")
    loc = pipeline.Localizer(cfg, comps)
    runs = loc.run({"semantic": True, "no_semantic": False})
    for name, res in runs.items():
        pipeline.write_results(out / name, res, _meta(cfg, name == "semantic", loc))
        evaluate_results(cfg.dataset.path, out / name)
    return cfg, out, runs


#: headless Chromium builds the tests can drive, in the order tried (Debian: chromium-headless-shell, chromium)
CHROMIUM = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")


@pytest.fixture(scope="session")
def browser():
    """The system's headless Chromium, driven by playwright (no browser download: executable_path). It
    skips with the reason where there is none, and fails under CI (env CI set), whose .ci/run installs it."""
    exe = next((shutil.which(n) for n in CHROMIUM if shutil.which(n)), None)
    why = None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        why = "playwright is not installed (it is in semloc's test extra: pip install -e '.[test]')"
    if why is None and exe is None:
        why = (f"no headless Chromium on PATH (tried {', '.join(CHROMIUM)}); Debian/Ubuntu: "
               "apt-get install chromium-headless-shell (.ci/run does)")
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"CI needs a browser for the report tests: {why}")
        pytest.skip(why)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe)
        yield b
        b.close()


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


def pytest_collection_modifyitems(config, items):
    """The slow tests, a block per module (their module fixtures set up once), spread evenly over the first
    half of the run. `pytest -n 2` hands each worker runs of consecutive tests (pytest-xdist's load
    scheduling), so slow tests bunched together (or all first) land on one worker; spread, both workers get
    their share early and the short tests fill the end instead of one long test running alone last."""
    slow = [it for it in items if it.get_closest_marker("slow") is not None]
    if not slow or len(slow) == len(items):
        return
    blocks: dict[str, list] = {}
    for it in slow:
        blocks.setdefault(it.nodeid.split("::", 1)[0], []).append(it)
    fast = [it for it in items if it.get_closest_marker("slow") is None]
    step = max(1, len(fast) // 2 // len(blocks))
    order = []
    for k, block in enumerate(blocks.values()):
        order += fast[(k - 1) * step:k * step] if k else []
        order += block
    order += fast[(len(blocks) - 1) * step:]
    assert len(order) == len(items) and len(set(map(id, order))) == len(items)
    items[:] = order
