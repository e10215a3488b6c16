"""Every option of every config group composes and builds through the registry."""
from __future__ import annotations

import re
from importlib import resources

import pytest
from omegaconf import OmegaConf

import semloc
from semloc.core.errors import MissingWeightsError
from semloc.core.interfaces import KINDS

GROUPS = ["features", "matcher", "retrieval", "segmentation", "map", "solver", "scorer", "dataset", "pipeline"]
COMMANDS = ["demo", "synth", "build-map", "localize", "evaluate", "compare", "train-segmenter"]


def yaml_options(group: str) -> list[str]:
    folder = resources.files("semloc.conf") / group
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml")) if folder.is_dir() else []


def all_options() -> list[tuple[str, str]]:
    reg = semloc.registry()
    out = set()
    for group in GROUPS:
        out.update((group, o) for o in yaml_options(group))
        if group in KINDS:
            out.update((group, n) for n in reg.names(group))
    return sorted(out)


def test_every_group_has_options():
    groups = {g for g, _ in all_options()}
    assert {"features", "matcher", "segmentation", "solver", "dataset", "pipeline"} <= groups


#: a learned component without weights by default -> the file that builds it: the authors' in ../shared
#: (a path under reference/official_weights), or a model semloc ships (semloc:NAME)
SHARED_WEIGHTS = {
    "superpoint": "magicleap_superpoint/superpoint_v1.pth",
    "r2d2": {"r2d2": "naver_r2d2/r2d2_WASF_N16.pt", "r2d2_paper": "naver_r2d2/r2d2_WASF_N8_big.pt"},
    "disk": "cvlab_disk/depth-save.pth",
    "aliked": {"aliked": "shiaoming_aliked/aliked-n16.pth", "aliked_n32": "shiaoming_aliked/aliked-n32.pth"},
    "xfeat": "verlab_xfeat/xfeat.pt",
    "espnetv2": "sacmehta_espnetv2/espnetv2_s_2.0_city_1024x512.pth",
    "deeplabv3plus": {"segmentation": "semloc:synth_day"},
}
#: learned components no file here builds, and where one is built with real weights instead
ELSEWHERE = {
    "lightglue": "LightGlue's files come from wheels: tests/plugins/features/test_lightglue.py",
    "d2net": "no official D2-Net file here: tests/plugins/features/test_d2net_train.py trains and loads one",
    "netvlad": "NetVLAD's Pitts30k file is not here: tests/plugins/retrieval/test_shipped_netvlad.py loads semloc's",
}
WEIGHTS_KEY = re.compile(r"([a-z_0-9]+(?:\.[a-z_0-9]+)*\.weights)=")


@pytest.mark.parametrize("group,option", all_options())
def test_option_composes_and_builds(group, option, shared, tmp_path):
    """Every option builds through the registry into the class its name registers; a learned component
    builds with its official file from ../shared where one is here (the key its error names gets it), and
    any other missing file must be a key listed in ELSEWHERE (a new learned component fails here)."""
    override = f"{group}=[{option}]" if group == "features" else f"{group}={option}"
    seg = [] if group == "segmentation" else ["segmentation=synth"]   # the default on real photos is ESPNetv2
    given: list[str] = ["features=[disk]"] if (group, option) == ("matcher", "lightglue") else []   # not SIFT's ratio test
    for _ in range(4):
        cfg = semloc.compose("localize", [*seg, override, f"dataset.path={tmp_path}", "map_dir=/tmp/m", "out=/tmp/o", *given])
        try:
            built = semloc.build_components(cfg)
            break
        except MissingWeightsError as exc:   # the message names the key to set; ../shared has the file or not
            m = WEIGHTS_KEY.search(str(exc))
            assert m, f"no `KEY.weights=` in the error: {exc}"
            key = m.group(1)
            node = OmegaConf.select(cfg, key.rsplit(".", 1)[0])
            name, label = str(node.name), key.split(".")[-2]     # the component, and its node's key
            if name == "deeplabv3plus" and node.get("backbone") == "resnet101":
                name = "deeplabv3plus_resnet101"                 # no ResNet-101 file here or shipped
            found = SHARED_WEIGHTS.get(name)
            found = found.get(label) if isinstance(found, dict) else found
            if found:
                path = found if found.startswith("semloc:") else shared / "reference" / "official_weights" / found
                given.append(f"{key}={path}")
                continue
            assert name in ELSEWHERE or name == "deeplabv3plus_resnet101", \
                f"{group}={option}: a learned component without weights here ({name}) names {key}: {exc}"
            return
    else:
        pytest.fail(f"{group}={option} still misses weights after {given}")
    if group == "features":
        assert type(built["features"][option]) is semloc.registry().get("features", cfg.features[option].name).cls
    elif group == "matcher":
        assert all(type(m) is semloc.registry().get("matcher", cfg.matcher.name).cls for m in built["matchers"].values())
    elif group in KINDS:
        assert type(built[group]) is semloc.registry().get(group, cfg[group].name).cls


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_config_composes(command):
    cfg = semloc.compose(command)
    if command not in ("synth", "evaluate", "train-segmenter"):
        assert list(cfg.features) == ["rootsift"] and cfg.solver.name == "weighted_ransac"   # the paper's SIFT
    else:
        assert "features" not in cfg and "solver" not in cfg      # these commands localize nothing


def test_the_defaults_read_no_ground_truth(tiny_world, tmp_path):
    """The defaults of a command are what a user with only images has: the map from the images, a model
    segmenter and, on a synthetic world, semloc's shipped models (recorded as `auto_picked`); on real photos
    the Cityscapes ESPNetv2 and DenseVLAD. Ground truth (label files, depth files) only when named."""
    from semloc.core import provenance
    from semloc.core.io.dataset import Dataset

    cfg = semloc.compose("localize", [f"dataset.path={tiny_world}", "map_dir=/tmp/m", "out=/tmp/o"])
    assert cfg.map.name == "mvs" and cfg.segmentation.weights == "semloc:synth_night"
    assert cfg.retrieval.name == "netvlad" and cfg.retrieval.weights == "semloc:netvlad_synth"
    assert dict(cfg.auto_picked) == {"segmentation": "synth", "retrieval": "netvlad_synth", "weights": "synth"}
    block = {"depth": provenance.depth_source(cfg, Dataset.open(tiny_world)), "segmentation": dict(cfg.segmentation)}
    assert provenance.flags(block) == []                      # no GT depth, no oracle labels, no GT SfM points
    real = tmp_path / "photos"
    real.mkdir()
    cfg = semloc.compose("localize", [f"dataset.path={real}", "map_dir=/tmp/m", "out=/tmp/o"])
    assert (cfg.map.name, cfg.segmentation.name, cfg.retrieval.name, cfg.weights) == ("mvs", "espnetv2", "densevlad", "default")
    named = semloc.compose("localize", [f"dataset.path={tiny_world}", "map=depth", "segmentation=label_files"])
    assert named.segmentation.oracle and named.map.name == "depth" and "segmentation" not in named.auto_picked


def test_features_is_a_list_group_and_options_override():
    cfg = semloc.compose("localize", ["features=[sift,rootsift]", "features.rootsift.max_keypoints=100"])
    assert list(cfg.features) == ["sift", "rootsift"]
    feats = semloc.build_features(cfg.features)
    assert feats["rootsift"].conf.max_keypoints == 100 and feats["rootsift"].conf.root


def test_no_target_paths_in_yaml():
    root = resources.files("semloc.conf")
    texts = [p.read_text() for g in [root, *[root / x for x in GROUPS]] if g.is_dir() for p in g.iterdir() if p.name.endswith(".yaml")]
    assert texts and not any("_target_" in t for t in texts)


def test_seed_propagates_to_solver():
    cfg = semloc.compose("localize", ["seed=7"])
    assert semloc.build("solver", cfg.solver).conf.seed == 7


PAPER_PIPELINES = ["hybrid", "sift", "rootsift", "r2d2", "superpoint", "d2net", "hybrid_no_semantic", "vocab_tree",
                   "hybrid_retrieval", "sparse_semantic", "netvlad_d2net", "densevlad_d2net", "semantic_match_consistency",
                   "hybrid_superpoint", "hybrid_aliked"]


@pytest.mark.parametrize("name", PAPER_PIPELINES)
def test_paper_pipelines_say_what_they_are_and_override_only_what_differs(name):
    cfg = semloc.compose("localize", [f"pipeline={name}", "dataset.path=/tmp/ds", "map_dir=/tmp/m", "out=/tmp/o"])
    assert cfg.method.name == name and cfg.method.description and cfg.method.reference
    base = semloc.compose("localize", ["dataset.path=/tmp/ds", "map_dir=/tmp/m", "out=/tmp/o"])
    assert cfg.solver == base.solver and cfg.segmentation == base.segmentation   # never changed by a pipeline
    if name.endswith("no_semantic") or "d2net_" in name or name.startswith(("netvlad_", "densevlad_")):
        assert cfg.semantic is False
    else:
        assert cfg.semantic is True


def test_semantic_match_consistency_scores_per_match_on_the_sparse_map():
    cfg = semloc.compose("localize", ["pipeline=semantic_match_consistency", "dataset.path=/d", "map_dir=/m", "out=/o"])
    assert cfg.scorer.name == "match_consistency" and cfg.map.name == "sparse" and list(cfg.features) == ["sift"]
    assert semloc.compose("localize", ["pipeline=hybrid"]).scorer.name == "image_consistency"


def test_a_pipeline_file_outside_semloc_through_hydra_searchpath(tmp_path):
    """docs/dataset.md's own pipeline file: it starts from semloc's sift pipeline and changes one option."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "dataset.md").read_text()
    yaml = re.search(r"```yaml\n# myconf/pipeline/mine.yaml\n(.*?)```", doc, re.S).group(1)
    (tmp_path / "pipeline").mkdir()
    (tmp_path / "pipeline" / "mine.yaml").write_text(yaml)
    cfg = semloc.compose("localize", [f"hydra.searchpath=[file://{tmp_path}]", "pipeline=mine", "dataset.path=d",
                                      "map_dir=m", "out=o"])
    assert cfg.method.name == "mine" and cfg.features.sift.max_keypoints == 2048
    assert list(cfg.features) == ["sift"] and cfg.retrieval.name == semloc.compose("localize", ["pipeline=sift"]).retrieval.name
