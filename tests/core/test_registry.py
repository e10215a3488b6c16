"""Plugin discovery and registration: third-party entry points, autoload switch, failures, errors."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import semloc
from semloc.core.errors import ComponentTypeError, ConfigError, DuplicateComponentError, UnknownComponentError
from semloc.core.interfaces import FeatureExtractor, Matcher
from semloc.core.registry import Registry, load_registry
from semloc.core.types import Image, LocalFeatures

PLUGIN = '''
from dataclasses import dataclass
import numpy as np
from semloc.core.hookspecs import hookimpl
from semloc.core.interfaces import FeatureExtractor
from semloc.core.types import LocalFeatures

@dataclass(frozen=True)
class CornerConf:
    count: int = 4

class Corners(FeatureExtractor):
    Conf = CornerConf
    def extract(self, image):
        n = self.conf.count
        return LocalFeatures("corners", np.zeros((n, 2)), np.ones(n), np.eye(n, 8))

@hookimpl
def semloc_register_features(register):
    register("corners", Corners)
'''


def make_dist(site: Path, dist: str, module: str, source: str, entry: str | None = None) -> None:
    """A minimal installed distribution: a module plus a dist-info with an entry point in group semloc."""
    (site / f"{module}.py").write_text(textwrap.dedent(source))
    info = site / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[semloc]\n{entry or module} = {module}\n")


@pytest.fixture
def site(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    make_dist(site, "semloc_corners", "semloc_corners_plugin", PLUGIN)
    make_dist(site, "semloc_broken", "semloc_broken_plugin", "raise RuntimeError('kaboom at import')\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.delenv("SEMLOC_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    return site


def test_third_party_plugin_registers_composes_and_builds(site, fresh_registry):
    reg = fresh_registry()
    entry = reg.get("features", "corners")
    assert entry.source == "semloc_corners"
    cfg = semloc.compose("localize", ["features=[sift,corners]", "features.corners.count=3"])
    extractors = semloc.build_features(cfg.features)
    assert sorted(extractors) == ["corners", "sift"]
    image = Image("x.png", np.zeros((8, 8, 3), np.uint8))
    assert len(extractors["corners"].extract(image)) == 3


def test_broken_plugin_is_reported_by_name_and_others_load(site, fresh_registry):
    reg = fresh_registry()
    failed = [e for e in reg.load_errors if e.source == "semloc_broken"]
    assert len(failed) == 1 and "kaboom at import" in failed[0].error
    assert "semloc_broken_plugin" in failed[0].plugin
    assert "corners" in reg.names("features") and "sift" in reg.names("features")


def test_autoload_off_drops_third_party_keeps_builtins(site, fresh_registry, monkeypatch):
    monkeypatch.setenv("SEMLOC_DISABLE_PLUGIN_AUTOLOAD", "1")
    reg = fresh_registry()
    assert "corners" not in reg.names("features")
    assert {"sift", "rootsift"} <= set(reg.names("features"))
    assert reg.load_errors == []


def test_cli_plugins_lists_third_party_with_its_package(site):
    env_path = f"{site}:{':'.join(p for p in sys.path if p)}"
    out = subprocess.run(
        [sys.executable, "-m", "semloc.cli", "plugins"], capture_output=True, text=True, env={"PYTHONPATH": env_path}
    )
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if " corners " in f" {l} ")
    assert line.split()[:3] == ["features", "corners", "semloc_corners"]
    assert "FAILED plugin" in out.stdout and "kaboom" in out.stdout
    assert any(l.split()[:3] == ["solver", "poselib", "semloc"] for l in out.stdout.splitlines())


def test_hook_raising_during_registration_is_isolated(tmp_path, monkeypatch):
    make_dist(tmp_path, "semloc_bad_hook", "semloc_bad_hook_plugin",
              "from semloc.core.hookspecs import hookimpl\n"
              "@hookimpl\ndef semloc_register_solver(register):\n    raise ValueError('no solver today')\n")
    make_dist(tmp_path, "semloc_typo", "semloc_typo_plugin",
              "from semloc.core.hookspecs import hookimpl\n"
              "@hookimpl\ndef semloc_register_feature(register):\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = load_registry(["semloc.plugins.solvers.baselines"], autoload=True)
    errors = {e.source: e.error for e in reg.load_errors}
    assert "no solver today" in errors["semloc_bad_hook"]
    assert "unknown hook 'semloc_register_feature'" in errors["semloc_typo"]
    assert reg.names("solver") == ["poselib", "pycolmap"]


@dataclass(frozen=True)
class _Conf:
    size: int = 1


class _Feat(FeatureExtractor):
    Conf = _Conf

    def extract(self, image):
        return LocalFeatures("x", np.zeros((0, 2)), np.zeros(0), np.zeros((0, 4)))


def test_duplicate_name_is_rejected_naming_both_sources():
    reg = Registry()
    reg.register("features", "dup_feat", _Feat, source="pkg_a")
    with pytest.raises(DuplicateComponentError, match=r"already registered by pkg_a.*pkg_b must choose another name"):
        reg.register("features", "dup_feat", _Feat, source="pkg_b")


def test_duplicate_from_plugin_does_not_replace_builtin(tmp_path, monkeypatch):
    make_dist(tmp_path, "semloc_hijack", "semloc_hijack_plugin",
              PLUGIN.replace('register("corners", Corners)', 'register("sift", Corners)'))
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = load_registry(["semloc.plugins.features.sift"], autoload=True)
    assert reg.get("features", "sift").source == "semloc"
    assert any("already registered" in e.error for e in reg.load_errors if e.source == "semloc_hijack")


def test_unknown_name_lists_registered():
    with pytest.raises(UnknownComponentError, match=r"unknown features component 'surf'; registered: .*rootsift, sift"):
        semloc.create("features", "surf")
    with pytest.raises(UnknownComponentError, match="kinds are"):
        semloc.create("detectors", "sift")


def test_unknown_option_names_key_and_component():
    with pytest.raises(ConfigError, match=r"unknown option 'max_kp' for features 'sift'; valid options: max_keypoints"):
        semloc.create("features", "sift", max_kp=10)


def test_wrong_type_and_failed_check_are_config_errors():
    with pytest.raises(ConfigError, match="features 'sift'"):
        semloc.create("features", "sift", max_keypoints="many")
    with pytest.raises(ConfigError, match="max_keypoints must be >= 0"):
        semloc.create("features", "sift", max_keypoints=-1)


def test_register_rejects_wrong_interface_and_bad_conf():
    reg = Registry()
    with pytest.raises(ComponentTypeError, match="subclass of Matcher"):
        reg.register("matcher", "feat_as_matcher", _Feat)

    class NoConf(Matcher):
        Conf = dict

        def match(self, a, b):
            raise NotImplementedError

    with pytest.raises(ComponentTypeError, match="Conf must be a dataclass"):
        reg.register("matcher", "no_conf", NoConf)


def test_create_returns_configured_component():
    sift = semloc.create("features", "sift", max_keypoints=4096)
    assert sift.conf.max_keypoints == 4096 and sift.conf.sigma == 1.6
