"""install.sh's warm-up compiles every numba signature the commands use: after it, build-map (map=mvs, whose
PatchMatch and matching are compiled) and localize (semantic and not, every solver option the pipelines set,
two feature kinds) add no file to a fresh NUMBA_CACHE_DIR. numba writes one cache file per compiled
signature, so a new file is a compile a user's first query (or image) would have waited for.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO
from tests.test_kill_resume import FAST

#: (overrides, what it covers); each is localized with and without semantics
LOCALIZE = [
    ([], "the default pipeline (weighted RANSAC, every candidate scored)"),
    (["solver=weighted_ransac_preemptive"], "preemptive scoring on a subset, support acceptance"),
    (["solver=weighted_ransac_full", "solver.local_optimization=true", "localize.max_scale_change=2"],
     "hybrid_superpoint_robust's solver options: LO-RANSAC, depth-plausible inliers"),
    (["solver.score=weighted"], "inliers weighted by the semantic score"),
    (["features=[sift,rootsift]", "solver.kind_score=log", "solver.kind_sampling=stratified"],
     "two feature kinds: kind groups in the score and the sampling"),
]
# (solver=poselib|pycolmap change only the final solver: the temporary poses, the one numba path there, are the
# default's, covered above)

RUN = """
import sys
import semloc
from semloc import pipeline
world, map_dir = sys.argv[1], sys.argv[2]
base = [f"dataset.path={world}", f"map_dir={map_dir}", "executor.workers=1", *sys.argv[3].split("|")]
cfg = semloc.compose("build-map", base + ["features=[rootsift,sift]"])   # both kinds' database features
pipeline.build_map(cfg, semloc.api.components(cfg))
for extra in sys.argv[4:]:
    cfg = semloc.compose("localize", base + ["out=unused", "localize.max_queries=4", *[e for e in extra.split("|") if e]])
    runs = pipeline.Localizer(cfg, semloc.api.components(cfg)).run({"semantic": True, "no_semantic": False})
    assert sum(r.localized for rs in runs.values() for r in rs) > 0, extra
"""


def _install_warmup() -> str:
    """The Python code install.sh runs to warm the kernels (read from install.sh, so the test follows it)."""
    m = re.search(r'^\.venv/bin/python -c "([^"]*warm[^"]*)"$', (REPO / "install.sh").read_text(), re.M)
    assert m, "install.sh has no `.venv/bin/python -c \"...warm...\"` line"
    return m.group(1)


def _cache_files(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file() and p.suffix == ".nbc"}


@pytest.mark.slow
def test_commands_compile_nothing_after_install_warmup(tiny_world, tmp_path):
    cache = tmp_path / "numba_cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    subprocess.run([sys.executable, "-c", _install_warmup()], env=env, check=True, capture_output=True)
    warmed = _cache_files(cache)
    assert any("batch_best" in f for f in warmed) and any("_cost_rows" in f for f in warmed)  # it warmed them here
    args = [str(tiny_world), str(tmp_path / "map"), "|".join(FAST), *("|".join(o) for o, _ in LOCALIZE)]
    r = subprocess.run([sys.executable, "-c", RUN, *args], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    added = sorted(_cache_files(cache) - warmed)
    assert not added, f"compiled after install's warm-up (a signature warm() does not cover): {added}"
