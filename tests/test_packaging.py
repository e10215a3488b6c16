"""One import namespace: `semloc.core`, `semloc.plugins.*`, `semloc.conf`; no top-level `core`/`plugins`."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

CHECK = r"""
import importlib, sys
for bad in ("core", "plugins", "conf"):
    try:
        importlib.import_module(bad)
    except ImportError:
        pass
    else:
        sys.exit(f"top-level {bad!r} is importable")
import semloc, semloc.core.types, semloc.plugins.features.sift, semloc.conf
cfg = semloc.compose("localize", ["features=[sift]"])
assert cfg.features.sift.max_keypoints == 4096 and cfg.solver.name == "weighted_ransac"
print(semloc.__file__)
print(semloc.core.__file__)
"""


def run_check(cwd: Path, extra_path: str | None = None) -> list[str]:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if extra_path:
        env["PYTHONPATH"] = extra_path
    out = subprocess.run([sys.executable, "-c", CHECK], cwd=cwd, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr + out.stdout
    return out.stdout.split()


def test_installed_package_imports_under_one_namespace(tmp_path):
    pkg_file, core_file = run_check(tmp_path)
    assert Path(core_file).parent.name == "core" and Path(pkg_file).parent.name == "semloc"


@pytest.mark.slow
def test_built_wheel_carries_configs_and_imports(tmp_path):
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(REPO)],
        capture_output=True, text=True,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("semloc-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "semloc/conf/features/sift.yaml" in names and "semloc/conf/localize.yaml" in names
    assert "semloc/core/registry.py" in names and "semloc/plugins/solvers/baselines.py" in names
    assert not any(n.startswith(("core/", "plugins/", "tests/", "conf/")) for n in names)
    # every built-in plugin package is in the wheel (a package missing from pyproject's list is not)
    for init in sorted((REPO / "plugins").glob("*/__init__.py")):
        assert f"semloc/plugins/{init.parent.name}/__init__.py" in names, init.parent.name
    target = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(target)
    pkg_file, core_file = run_check(tmp_path, str(target))
    assert Path(pkg_file).is_relative_to(target) and Path(core_file).is_relative_to(target)
