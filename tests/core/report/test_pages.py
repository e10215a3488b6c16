"""core.report.pages: the pure helpers (poses of a results.json, slug, thresholds, a query's status and the
page's order: failed, wrong, unknown, right), the atomic page write, and run_page on a tiny hand-made run
that draws no picture (no map, no query of the dataset)."""
from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from semloc.core.report import pages
from semloc.core.report.model import ReportConf, Run

S = np.sqrt(0.5)


# -- poses ----------------------------------------------------------------------------------------------------
def test_poses_of_the_localized_queries_with_a_pose():
    doc = {"queries": [
        {"name": "a.jpg", "localized": True, "cam_from_world": [S, 0, 0, S, 1, 2, 3]},    # 90 deg about z
        {"name": "b.jpg", "localized": False, "cam_from_world": [1, 0, 0, 0, 0, 0, 0]},   # a pose, but not localized
        {"name": "c.jpg", "localized": True, "cam_from_world": None},
        {"name": "d.jpg", "localized": True},
        {"name": "e.jpg", "cam_from_world": [1, 0, 0, 0, 0, 0, 0]},                       # no `localized`
        {"name": "f.jpg", "localized": True, "cam_from_world": [2, 0, 0, 0, -1, 0, 0.5]},   # q not unit
    ]}
    got = pages.poses(doc)
    assert sorted(got) == ["a.jpg", "f.jpg"]
    a = got["a.jpg"]
    np.testing.assert_allclose(a.R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(a.tvec, [1, 2, 3])
    np.testing.assert_allclose(a.center, [-2, 1, -3], atol=1e-12)     # -R^T t by hand
    np.testing.assert_allclose(got["f.jpg"].qvec, [1, 0, 0, 0])
    np.testing.assert_allclose(got["f.jpg"].center, [1, 0, -0.5])
    assert pages.poses({"queries": []}) == {}


# -- slug -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, expected", [
    ("semantic", "semantic"),
    ("no_semantic", "no_semantic"),
    ("query/night/q 001.jpg", "query_night_q_001.jpg"),
    ("a..b-c_d.png", "a..b-c_d.png"),
    ("results/sift+lightglue", "results_sift_lightglue"),
    ("  x  y  ", "x_y"),
    ("/abs/path/", "abs_path"),
    ("café crème", "caf_cr_me"),
    ("///", "_"),
    ("", "_"),
    ("é", "_"),
])
def test_slug_by_hand(name, expected):
    assert pages.slug(name) == expected


def test_slug_is_a_safe_file_and_anchor_name():
    for name in ["q/1 2#3?.jpg", "ümlaut/ö.png", "a\tb\nc", "<script>", "x" * 3]:
        s = pages.slug(name)
        assert re.fullmatch(r"[A-Za-z0-9._-]+", s), (name, s)
        assert "/" not in s and " " not in s


# -- thresholds -----------------------------------------------------------------------------------------------
EV = {"thresholds": {"standard": [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]], "fine": [[0.1, 1.0], [0.2, 2.0]]},
      "conditions": {"all": {"thresholds": "standard"}, "night": {"thresholds": "fine"}, "day": {"thresholds": "standard"}}}


def test_thresholds_of_a_condition_fall_back_to_all():
    assert pages.thresholds(EV, "night") == [[0.1, 1.0], [0.2, 2.0]]
    assert pages.thresholds(EV, "day") == [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]
    assert pages.thresholds(EV, None) == [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]
    assert pages.thresholds(EV, "fog") == [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]   # not evaluated alone


def test_no_evaluation_no_thresholds():
    assert pages.thresholds(None, "night") is None
    assert pages.thresholds({}, None) is None


# -- a query's status -----------------------------------------------------------------------------------------
STD = [[0.25, 2.0], [0.5, 5.0], [5.0, 10.0]]


@pytest.mark.parametrize("q, err, thr, expected", [
    ({"localized": False}, None, STD, ("failed", "not localized", 0.0)),
    ({"localized": False, "error": "RANSAC failed"}, [9.0, 9.0], STD, ("failed", "error", 0.0)),
    ({}, None, None, ("failed", "not localized", 0.0)),
    ({"localized": True}, None, STD, ("unknown", "localized (no ground truth)", 0.0)),
    ({"localized": True}, [0.1, 0.5], None, ("unknown", "localized (no ground truth)", 0.0)),
    ({"localized": True}, [0.1, 1.5], STD, ("right", "within 0.25 m, 2°", -0.1)),
    ({"localized": True}, [0.25, 2.0], STD, ("right", "within 0.25 m, 2°", -0.25)),       # on the threshold
    ({"localized": True}, [0.3, 0.1], STD, ("wrong", "beyond 0.25 m, 2°", -0.3)),
    ({"localized": True}, [0.1, 2.5], STD, ("wrong", "beyond 0.25 m, 2°", -0.1)),         # rotation alone
    ({"localized": True}, [0.4, 4.0], STD, ("wrong", "beyond 0.25 m, 2°", -0.4)),         # only the finest counts
    ({"localized": True}, [0.05, 0.5], [[0.1, 1.0]], ("right", "within 0.1 m, 1°", -0.05)),
])
def test_status_by_hand(q, err, thr, expected):
    assert pages._status(q, err, thr) == expected


def test_the_page_order_is_failed_wrong_unknown_right():
    assert sorted(pages.ORDER, key=pages.ORDER.get) == ["failed", "wrong", "unknown", "right"]


# -- write_text -----------------------------------------------------------------------------------------------
def test_write_text_writes_utf8_and_creates_the_folder(tmp_path):
    path = tmp_path / "new" / "run.html"
    pages.write_text(path, "<p>0.25 m, 2° ✓</p>")
    assert path.read_bytes() == "<p>0.25 m, 2° ✓</p>".encode("utf-8")
    pages.write_text(path, "second")
    assert path.read_text() == "second"
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.html"]


def test_write_text_is_atomic_a_failed_write_keeps_the_old_page(tmp_path, monkeypatch):
    path = tmp_path / "run.html"
    path.write_text("old page")
    real = Path.write_bytes
    during = []

    def half_then_fail(self, data):
        real(self, data[: len(data) // 2])
        during.append((self != path, path.read_text()))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", half_then_fail)
    with pytest.raises(OSError, match="No space"):
        pages.write_text(path, "new page " * 100)
    monkeypatch.undo()
    assert during == [(True, "old page")]          # the half-written bytes went elsewhere
    assert path.read_text() == "old page"
    assert [p.name for p in tmp_path.iterdir()] == ["run.html"]   # no temporary file left


# -- run_page on a run that draws no picture ------------------------------------------------------------------
def _empty_dataset():
    """What run_page reads of a dataset when no query is one of its images and there is no map."""
    return SimpleNamespace(database=[], queries=[], query_ground_truth=lambda: {})


def _run(tmp_path, name="run <1>"):
    queries = [
        {"name": "r1.jpg", "localized": True},
        {"name": "f1.jpg", "localized": False},
        {"name": "w1.jpg", "localized": True, "condition": "night"},
        {"name": "u1.jpg", "localized": True},
        {"name": "w2.jpg", "localized": True},
        {"name": "f2.jpg", "localized": False, "error": "boom"},
        {"name": "r2.jpg", "localized": True, "accepted": True},
    ]
    ev = {"thresholds": {"standard": [[0.25, 2.0], [0.5, 5.0]], "fine": [[0.1, 1.0]]},
          "conditions": {"all": {"thresholds": "standard"}, "night": {"thresholds": "fine"}},
          "errors": {"r1.jpg": [0.1, 1.0], "w1.jpg": [0.15, 0.5], "w2.jpg": [2.0, 1.0], "r2.jpg": [0.2, 0.5],
                     "f1.jpg": [float("inf"), float("inf")]}}
    doc = {"queries": queries, "num_localized": 5, "num_accepted": 1}
    return Run(name, tmp_path / "results", doc, ev, ["no weights"])


def _section_ids(text):
    return re.findall(r'<section class="query (\w+)" id="q-([^"]+)"', text)


def test_run_page_orders_failures_first_then_larger_errors_first(tmp_path):
    run = _run(tmp_path)
    out = tmp_path / "report"
    name = pages.run_page(run, _empty_dataset(), None, tmp_path / "map", out, ReportConf())
    assert name == "run_1.html"
    text = (out / name).read_text()
    got = _section_ids(text)
    # failed (either order), wrong: 2.0 m then w1 (0.15 m is beyond night's 0.1 m), unknown, right: 0.2 m then 0.1 m
    assert sorted(got[:2]) == [("failed", "f1.jpg"), ("failed", "f2.jpg")]
    assert got[2:] == [("wrong", "w2.jpg"), ("wrong", "w1.jpg"), ("unknown", "u1.jpg"), ("right", "r2.jpg"), ("right", "r1.jpg")]
    assert "<title>semloc report: run &lt;1&gt;</title>" in text
    assert '<span class="flag">no weights</span>' in text
    assert "7 queries from" in text and "5 localized, 1 accepted; 7 shown below" in text
    assert 'href="index.html"' in text
    assert "no map points at" in text and "points.ply" in text


def test_run_page_sections_carry_status_text_and_facts(tmp_path):
    out = tmp_path / "report"
    text = (out / pages.run_page(_run(tmp_path), _empty_dataset(), None, tmp_path / "map", out, ReportConf())).read_text()
    sections = dict(zip([i for _, i in _section_ids(text)], text.split('<section class="query ')[1:]))
    assert '<span class="status">beyond 0.1 m, 1°</span>' in sections["w1.jpg"]
    assert '<span class="noflag">night</span>' in sections["w1.jpg"]
    assert "error 0.150 m, 0.50°" in sections["w1.jpg"]
    assert '<span class="status">within 0.25 m, 2°</span>' in sections["r2.jpg"] and "accepted" in sections["r2.jpg"]
    assert '<span class="status">error</span>' in sections["f2.jpg"]
    assert '<span class="status">not localized</span>' in sections["f1.jpg"]
    assert "error inf" not in sections["f1.jpg"]                 # an infinite error is not printed
    assert '<span class="status">localized (no ground truth)</span>' in sections["u1.jpg"]
    assert all("not a query of the dataset: no pictures" in s for s in sections.values())
    assert "<img" not in text


def test_run_page_max_queries_keeps_the_first_of_the_order(tmp_path):
    out = tmp_path / "report"
    text = (out / pages.run_page(_run(tmp_path, "r"), _empty_dataset(), None, tmp_path / "map", out,
                                 ReportConf(max_queries=3))).read_text()
    got = _section_ids(text)
    assert len(got) == 3 and sorted(got[:2]) == [("failed", "f1.jpg"), ("failed", "f2.jpg")] and got[2] == ("wrong", "w2.jpg")
    assert "3 shown below" in text
    text0 = (out / pages.run_page(_run(tmp_path, "r0"), _empty_dataset(), None, tmp_path / "map", out,
                                  ReportConf(max_queries=0))).read_text()
    assert _section_ids(text0) == [] and "0 shown below" in text0
