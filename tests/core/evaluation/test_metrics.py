import numpy as np
import pytest

from semloc.core.evaluation.metrics import evaluate, format_table
from semloc.core.geometry import qvec_to_rotmat
from semloc.core.types import Pose


def test_recall_per_condition_and_threshold_sets():
    gt = {f"q{i}": Pose.identity() for i in range(4)}
    rot3 = Pose.from_Rt(qvec_to_rotmat(np.array([np.cos(np.radians(1.5)), 0, 0, np.sin(np.radians(1.5))])), np.zeros(3))
    est = {
        "q0": Pose(np.array([1.0, 0, 0, 0]), np.array([0.1, 0, 0])),    # 0.1 m, 0 deg
        "q1": Pose(np.array([1.0, 0, 0, 0]), np.array([0.8, 0, 0])),    # 0.8 m: only the 5 m bin
        "q2": rot3,                                                     # 0 m, 3 deg: 0.5m/5deg bin
    }                                                                   # q3 not localized
    res = evaluate(est, gt, {"q0": "day", "q1": "day", "q2": "night", "q3": "night"})
    c = res["conditions"]
    assert c["day"]["recall"]["benchmark"] == [0.5, 0.5, 1.0]
    assert c["night"]["recall"]["benchmark"] == [0.0, 0.5, 0.5]
    assert c["night"]["recall"]["aachen_night"] == [0.0, 0.5, 0.5]
    assert c["day"]["recall"]["aachen_night"] == [0.5, 1.0, 1.0]
    assert c["all"]["num_queries"] == 4 and c["all"]["localized"] == 3
    assert np.isclose(c["day"]["median_position"], 0.45)
    assert "night" in format_table(res)


def test_retrieval_recall_counts_images_that_see_the_same_scene():
    from semloc.core.evaluation.metrics import retrieval_recall

    q = Pose.identity()                                            # at the origin, looking along +z
    near = Pose(np.array([1.0, 0, 0, 0]), np.array([0, 0, -3.0]))  # 3 m away, same direction
    far = Pose(np.array([1.0, 0, 0, 0]), np.array([0, 0, -30.0]))  # 30 m away
    back = Pose(np.array([0.0, 1, 0, 0]), np.zeros(3))             # same place, facing the other way
    res = retrieval_recall({"q": ["far", "back", "near"]}, {"near": near, "far": far, "back": back}, {"q": q}, {"q": "night"},
                           ks=(1, 2, 3))
    assert res["night"] == {"@1": 0.0, "@2": 0.0, "@3": 1.0} and res["all"]["@3"] == 1.0


def test_queries_without_conditions_are_counted_once_in_all():
    from semloc.core.evaluation.metrics import evaluate
    from semloc.core.types import Pose

    gt = {"a.jpg": Pose.identity(), "b.jpg": Pose.identity()}
    res = evaluate({"a.jpg": Pose.identity()}, gt, {"a.jpg": "all", "b.jpg": "all"})
    assert list(res["conditions"]) == ["all"] and res["conditions"]["all"]["num_queries"] == 2
    assert res["conditions"]["all"]["recall"]["benchmark"] == [0.5, 0.5, 0.5]


def test_aachen_night_is_scored_at_its_own_thresholds():
    """Aachen's night queries count at (0.5 m, 2) / (1 m, 5) / (5 m, 10); RobotCar's night and every
    other dataset's at (0.25 m, 2) / (0.5 m, 5) / (5 m, 10). A 0.4 m / 1 deg error is therefore a
    finest-bin hit for an Aachen night query only."""
    from semloc.core.evaluation.metrics import official_set

    gt = {"n": Pose.identity(), "d": Pose.identity()}
    est = {k: Pose(np.array([1.0, 0, 0, 0]), np.array([0.4, 0, 0])) for k in gt}
    conds = {"n": "night", "d": "day"}
    aachen = evaluate(est, gt, conds, "aachen")["conditions"]
    assert aachen["night"]["thresholds"] == "aachen_night" and aachen["night"]["official"] == [1.0, 1.0, 1.0]
    assert aachen["day"]["thresholds"] == "benchmark" and aachen["day"]["official"] == [0.0, 1.0, 1.0]
    robotcar = evaluate(est, gt, conds, "robotcar")["conditions"]
    assert robotcar["night"]["official"] == [0.0, 1.0, 1.0]
    assert official_set("night-rain", "aachen") == "aachen_night" and official_set("night-rain", "robotcar") == "benchmark"
    assert "0.5m,2°" in format_table(evaluate(est, gt, conds, "aachen"))


def test_acceptance_precision_and_rejected_wrong_by_hand():
    """Four queries: accepted and right, accepted and wrong, rejected and wrong, rejected but right;
    plus one never localized (rejected, wrong). Precision 1/2, rejected-wrong 2/3, recall 1/2."""
    from semloc.core.evaluation.metrics import acceptance

    gt = {k: Pose.identity() for k in "abcde"}
    good, bad = Pose.identity(), Pose(np.array([1.0, 0, 0, 0]), np.array([3.0, 0, 0]))
    est = {"a": good, "b": bad, "c": bad, "d": good}
    acc = acceptance({"a": True, "b": True, "c": False, "d": False, "e": False}, est, gt, {k: "day" for k in gt})
    assert pytest.approx(acc["all"]) == {"queries": 5, "accepted": 2, "right": 2, "precision": 0.5,
                                         "rejected_wrong": 2 / 3, "recall": 0.5}


def test_thresholds_of_the_config_and_of_the_dataset_replace_the_benchmarks(tmp_path):
    """A scene in other units: errors of 0.015 and 0.04 units read 100 % at the metric thresholds; a custom
    set (config, or DATASET/thresholds.txt) scores them by hand: 0.015 is within (0.02, 2) and (0.05, 5),
    not (0.01, 1); 0.04 only within (0.05, 5)."""
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from semloc.core.errors import ConfigError, DatasetError
    from semloc.core.evaluation.metrics import acceptance, threshold_sets
    from semloc.core.io.dataset import Dataset

    gt = {"a": Pose.identity(), "b": Pose.identity()}
    est = {"a": Pose(np.array([1.0, 0, 0, 0]), np.array([0.015, 0, 0])), "b": Pose(np.array([1.0, 0, 0, 0]), np.array([0, 0.04, 0]))}
    conds = {"a": "day", "b": "night"}
    assert evaluate(est, gt, conds)["conditions"]["all"]["official"] == [1.0, 1.0, 1.0]
    conf = OmegaConf.create({"thresholds": [[0.01, 1], [0.02, 2], [0.05, 5]], "thresholds_by_condition": {}})
    res = evaluate(est, gt, conds, None, threshold_sets({}, conf))
    c = res["conditions"]
    assert c["all"]["thresholds"] == "custom" and c["all"]["official"] == [0.0, 0.5, 1.0]
    assert c["day"]["official"] == [0.0, 1.0, 1.0] and c["night"]["official"] == [0.0, 0.0, 1.0]
    assert c["all"]["recall"]["benchmark"] == [1.0, 1.0, 1.0]          # the benchmark's sets are still reported
    assert "0.01,1° / 0.02,2°" in format_table(res)     # in the scene's units, not metres
    # the dataset's file, per condition; the config's set for every condition comes on top of its `*`
    (tmp_path / "thresholds.txt").write_text("# scene units\n* 0.1 1 0.2 2 0.5 5\nnight 0.03 1 0.04 2 0.05 5\n")
    declared = Dataset.thresholds.fget(SimpleNamespace(root=tmp_path))
    assert declared == {"*": ((0.1, 1.0), (0.2, 2.0), (0.5, 5.0)), "night": ((0.03, 1.0), (0.04, 2.0), (0.05, 5.0))}
    res = evaluate(est, gt, conds, None, threshold_sets(declared, None))["conditions"]
    assert res["night"]["thresholds"] == "custom:night" and res["night"]["official"] == [0.0, 1.0, 1.0]
    assert res["day"]["thresholds"] == "custom" and res["day"]["official"] == [1.0, 1.0, 1.0]
    # the config's set for every condition replaces the whole file: night too is scored with it
    both = threshold_sets(declared, conf)
    assert both == {"*": ((0.01, 1.0), (0.02, 2.0), (0.05, 5.0))}
    assert evaluate(est, gt, conds, None, both)["conditions"]["night"]["official"] == [0.0, 0.0, 1.0]
    by_cond = OmegaConf.create({"thresholds": None, "thresholds_by_condition": {"day": [[0.001, 1], [0.002, 2], [0.02, 5]]}})
    assert set(threshold_sets(declared, by_cond)) == {"*", "night", "day"}
    # acceptance judges "right" at the finest official threshold: 0.03 units for night (b at 0.04 is wrong)
    acc = acceptance({"a": True, "b": True}, est, gt, conds, None, threshold_sets(declared, None))
    assert acc["day"]["precision"] == 1.0 and acc["night"]["precision"] == 0.0
    with pytest.raises(ConfigError, match="evaluate.thresholds"):
        threshold_sets({}, OmegaConf.create({"thresholds": [[0.01]]}))
    with pytest.raises(ConfigError, match="finest"):                 # the first pair is the finest
        threshold_sets({}, OmegaConf.create({"thresholds": [[0.05, 5], [0.01, 1], [0.02, 2]]}))
    (tmp_path / "thresholds.txt").write_text("night 0.5 2 1\n")
    with pytest.raises(DatasetError, match="thresholds.txt:1"):
        Dataset.thresholds.fget(SimpleNamespace(root=tmp_path))


def test_evaluate_names_aachen_only_for_a_dataset_that_is_not_synthetic(tiny_results, tmp_path, caplog):
    """A synthetic world says what it is (benchmark.txt: synth) and evaluate says nothing of Aachen there; a
    dataset with night queries and no benchmark.txt is told how its night is scored and how to score Aachen's."""
    import logging
    import shutil

    from semloc.commands import evaluate_results
    from semloc.core.io.dataset import Dataset

    cfg, out, _ = tiny_results
    world = cfg.dataset.path
    assert Dataset.open(world).benchmark == "synth"
    runs = tmp_path / "run"                 # a copy: tiny_results is read-only for the tests sharing it
    shutil.copytree(out / "semantic", runs)
    with caplog.at_level(logging.INFO, logger="semloc.commands"):
        evaluate_results(world, runs)
    assert "benchmark.txt" not in caplog.text
    older = tmp_path / "older_world"        # a synthetic world written before benchmark.txt: still no Aachen hint
    shutil.copytree(world, older, ignore=shutil.ignore_patterns("benchmark.txt"))
    with caplog.at_level(logging.INFO, logger="semloc.commands"):
        evaluate_results(older, runs)
    assert Dataset.open(older).benchmark is None and "benchmark.txt" not in caplog.text
    real = tmp_path / "imported"       # the same files, as a dataset of unknown origin (no synthetic.json)
    shutil.copytree(world, real, ignore=shutil.ignore_patterns("synthetic.json", "benchmark.txt"))
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="semloc.commands"):
        result = evaluate_results(real, runs)
    assert "has no benchmark.txt: its night queries are scored at the standard thresholds" in caplog.text
    assert "write `aachen` into" in caplog.text and result["benchmark"] is None
