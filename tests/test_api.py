"""semloc.api: composition as the CLI does it (the `auto` groups, the map's own options)."""
from __future__ import annotations

import pytest

import semloc
from semloc import api


def test_keys_of_an_auto_group_apply_to_the_option_it_resolves_to(tmp_path):
    """segmentation.weights=FILE with the default segmentation=auto: the key exists only on the resolved
    option (ESPNetv2 on real photos), so composing must not refuse it."""
    cfg = semloc.compose("localize", [f"dataset.path={tmp_path}", "segmentation.weights=/w/espnet.pth"])
    assert cfg.segmentation.name == "espnetv2" and cfg.segmentation.weights == "/w/espnet.pth"
    assert cfg.auto_picked.segmentation == "espnetv2"
    named = semloc.compose("localize", [f"dataset.path={tmp_path}", "segmentation=synth", "segmentation.scale=0.5"])
    assert named.segmentation.name == "deeplabv3plus" and named.segmentation.scale == 0.5
    assert "segmentation" not in named.auto_picked


def test_build_components_is_the_builder_as_a_dict(tmp_path):
    cfg = semloc.compose("localize", [f"dataset.path={tmp_path}", "segmentation=synth", "retrieval=densevlad"])
    built = semloc.build_components(cfg)
    assert set(built) == {"features", "matchers", "retrieval", "segmentation", "map", "solver", "temp_solver", "scorer"}
    assert list(built["features"]) == ["rootsift"]


def test_command_config_drops_segmentation_for_a_run_without_labels(tmp_path):
    cfg = api.command_config("build-map", [f"dataset.path={tmp_path}", "semantic=false", "localize.drop_dynamic_matches=false"])
    assert cfg.segmentation.name == "none" and cfg.segmentation_auto


@pytest.mark.slow
def test_the_python_example_of_docs_dataset_md_runs(tiny_world, tmp_path, capsys, monkeypatch):
    """docs/dataset.md's Python example as written, on the tiny world (its map from the world's depth and
    label files, to be quick: the example's own defaults build it from the images)."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "dataset.md").read_text()
    code = re.search(r"## From Python\n\n```python\n(.*?)```", doc, re.S).group(1)
    assert 'paths = ["dataset.path=mydata", "map_dir=mymap"]' in code
    code = code.replace('paths = ["dataset.path=mydata", "map_dir=mymap"]',
                        f'paths = ["dataset.path={tiny_world}", "map_dir={tmp_path / "map"}", "map=depth", '
                        '"segmentation=label_files"]')
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/dataset.md", "exec"), {})
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 12 and sum("Pose(" in ln or "qvec" in ln for ln in lines) >= 6, lines[:3]
