"""The `semloc` command: listing, help, composition errors, one-line reasons and exit codes."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from semloc.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_plugins_lists_builtins(capsys):
    assert main(["plugins"]) == 0
    rows = [l.split()[:3] for l in capsys.readouterr().out.splitlines()]
    for kind, name in [("features", "sift"), ("features", "rootsift"), ("matcher", "nearest_neighbor"),
                       ("solver", "poselib"), ("solver", "pycolmap"), ("segmentation", "label_files")]:
        assert [kind, name, "semloc"] in rows


def test_plugins_lists_the_config_options_the_readme_names(capsys):
    """`semloc plugins` also lists each group's config options (the names a command line takes, e.g.
    segmentation=synth, solver=weighted_ransac_full), and every one listed composes."""
    import semloc

    assert main(["plugins"]) == 0
    groups = {ln.split()[0]: ln.split(None, 1)[1].split(", ") for ln in capsys.readouterr().out.split("config options")[1]
              .strip().splitlines()[1:]}
    for group, option in [("segmentation", "synth"), ("retrieval", "netvlad_synth"), ("solver", "weighted_ransac_full"),
                          ("features", "r2d2_paper"), ("matcher", "mutual_nn_ratio"), ("pipeline", "hybrid")]:
        assert option in groups[group], (group, groups[group])
    for group in ("solver", "map", "scorer"):
        for option in groups[group]:
            assert semloc.compose("localize", [f"{group}={option}", "dataset.path=d", "map_dir=m", "out=o"])[group]


@pytest.mark.parametrize("command", ["demo", "synth", "build-map", "localize", "evaluate", "compare", "report", "export-map"])
def test_help_says_what_and_shows_config(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"semloc {command}: ") and "usage: semloc " + command in out and "config" in out


def test_help_reflects_overrides(capsys):
    assert main(["localize", "--help", "features=[rootsift]", "solver=pycolmap"]) == 0
    out = capsys.readouterr().out
    assert "rootsift:" in out and "name: pycolmap" in out


def test_unknown_command_and_unknown_option(capsys):
    assert main(["localise"]) == 2
    assert "unknown command 'localise'" in capsys.readouterr().err
    assert main(["localize", "features=[surf]", "map_dir=m", "out=o"]) == 2
    err = capsys.readouterr().err
    assert "unknown features option 'surf'" in err and "sift" in err


def test_missing_required_option_is_one_line_reason(capsys):
    assert main(["localize", "dataset.path=x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "map_dir, out" in err[0]


def test_console_script_runs():
    exe = Path(sys.executable).with_name("semloc")
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "plugins" in out.stdout


def test_demo_names_a_next_pipeline_whose_command_runs_it():
    """The demo's last line names a pipeline and a command; the command composes to that pipeline
    (SuperPoint with the official weights, NetVLAD with the shipped model, the demo's segmenter) and
    fetches weights that exist; that run names the hybrid next, and the hybrid's run names nothing."""
    import semloc
    from semloc.commands import next_to_try
    from semloc.core.io.weights import CATALOGUE

    demo = semloc.compose("demo", ["out=here"])
    want = [["superpoint"], ["sift", "superpoint"]]
    for i, kinds in enumerate(want):
        line = next_to_try(demo)
        get, run = line.splitlines()[1].split("&&")
        assert get.split() == ["semloc", "weights", "get=superpoint"] and "superpoint" in CATALOGUE
        words = run.split()
        assert words[:2] == ["semloc", "demo"] and f"out={demo.out}_{demo_name(words)}" in words   # not over the last results
        cfg = semloc.compose("demo", words[2:])
        assert list(cfg.features) == kinds and cfg.features.superpoint.weights == "official:superpoint"
        assert cfg.retrieval.name == "netvlad" and cfg.retrieval.weights == "semloc:netvlad_synth"   # the shipped model
        assert cfg.segmentation == demo.segmentation       # the demo's shipped segmenter, not label files
        demo = cfg
    assert next_to_try(demo) is None


def demo_name(words: list[str]) -> str:
    return next(w.split("=", 1)[1] for w in words if w.startswith("pipeline="))
