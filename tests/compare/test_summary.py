"""The summary's arithmetic, the table, the CSV and the page, on hand-written attempt
folders whose figures are worked out here (no simulation)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import pytest

from autobiopsy.compare.plan import AttemptSpec, CompareOptions
from autobiopsy.compare.run import OUTPUTS, write_outputs
from autobiopsy.compare.summary import collect, summarise, table_md
from autobiopsy.reporting.check import scan_page
from tests.compare.helpers import result, write_attempt
from tests.reporting.browser import assert_page_loads

T0 = (600.0, 10.0, 40.0)
T1 = (700.0, -20.0, 50.0)


def plan(root: Path) -> list[AttemptSpec]:
    return [AttemptSpec(profile=f"/p/{n}.yaml", name=n, index=i, seed=i, phantom_seed=None,
                        sets=(), run_dir=str(root / "attempts" / n / str(i)))
            for i in range(2) for n in ("imp", "pos")]


@pytest.fixture
def folders(tmp_path: Path) -> list[AttemptSpec]:
    specs = plan(tmp_path)
    by = {(s.name, s.index): s for s in specs}
    s = by["imp", 0]
    write_attempt(Path(s.run_dir), s.as_json(),
                  [result(0, 0, 4.0, True, T0), result(1, 1, 6.0, True, T1)],
                  {0: 20.0, 1: 30.0}, [0, 1],
                  {"force_mean_n": 5.0, "force_sd_n": 1.0, "force_max_n": 7.0,
                   "path_out_of_contact": 0.0, "scan_time_s": 10.0}, (10, 10))
    s = by["imp", 1]
    t0_moved = (602.0, 10.0, 42.0)
    write_attempt(Path(s.run_dir), s.as_json(),
                  [result(0, 0, 2.0, True, t0_moved),
                   result(1, None, None, False, T1, match="false_lesion")],
                  {0: 22.0, 1: 28.0}, [0],
                  {"force_mean_n": 3.0, "force_sd_n": 1.0, "force_max_n": 6.0,
                   "path_out_of_contact": 0.5, "scan_time_s": 30.0}, (10, 5), missed=1)
    s = by["pos", 0]
    write_attempt(Path(s.run_dir), s.as_json(), [], {}, [], None, (0, 0), status="failed")
    return specs  # pos attempt 1 never ran


def test_the_figures_pool_the_attempts(folders: list[AttemptSpec]) -> None:
    summary = summarise(folders, collect(folders), phantoms=None)
    imp, pos = summary["profiles"]
    assert [imp["profile"], pos["profile"]] == ["imp", "pos"]
    assert summary["seeds"] == [0, 1] and summary["attempts"] == 2
    # errors 4, 6, 2 mm (the false lesion has none): mean 4, SD 2
    assert imp["mean_error_mm"] == pytest.approx(4.0)
    assert imp["sd_error_mm"] == pytest.approx(2.0)
    assert imp["mean_time_s"] == pytest.approx(25.0)
    assert (imp["targets_attempted"], imp["successes"], imp["true_targets"]) == (4, 3, 4)
    assert (imp["false_lesions"], imp["missed"], imp["hits"]) == (1, 1, 3)
    assert imp["out_of_contact_pct"] == pytest.approx(25.0)  # 5 of 20 frames
    # scan-time weighted (10 s and 30 s): mean 3.5 N; E[f^2] = (10*26 + 30*10)/40 = 14
    assert imp["force_mean_n"] == pytest.approx(3.5)
    assert imp["force_sd_n"] == pytest.approx(math.sqrt(14 - 3.5**2), abs=1e-4)
    assert imp["force_max_n"] == pytest.approx(7.0)
    assert imp["path_out_of_contact_pct"] == pytest.approx(37.5)
    t1, t2 = imp["per_target"]
    assert (t1["target"], t2["target"]) == ("T1", "T2")
    assert t1["coordinates_mm"] == pytest.approx([601.0, 10.0, 41.0])
    assert t1["mean_error_mm"] == pytest.approx(3.0)
    assert t1["sd_error_mm"] == pytest.approx(math.sqrt(2), abs=1e-4)
    assert (t1["mean_time_s"], t1["needles"], t1["successes"]) == (21.0, 2, 2)
    # the false lesion's needle is no needle into T2
    assert (t2["needles"], t2["mean_error_mm"], t2["mean_time_s"]) == (1, 6.0, 30.0)
    # the failed attempt is counted, the one not run too
    assert (pos["attempts"], pos["attempts_ended"], pos["attempts_failed"],
            pos["attempts_not_run"]) == (2, 1, 1, 1)
    assert pos["failed"] == [{"attempt": 0, "status": "failed", "failed_step": "needles",
                              "error_type": "NeedleError", "error": "stuck"}]
    assert pos["mean_error_mm"] is None and pos["per_target"] == []


def test_the_table_is_laid_out_like_table_one(folders: list[AttemptSpec]) -> None:
    text = table_md(summarise(folders, collect(folders), phantoms=None))
    lines = text.splitlines()
    head = next(ln for ln in lines if ln.startswith("| Target"))
    assert head == ("| Target | Coordinates x, y, z (mm) | imp: error (mm) | imp: time (s) "
                    "| pos: error (mm) | pos: time (s) |")
    assert "| T1 | 601.0, 10.0, 41.0 | 3.00 ± 1.41 | 21.0 | – | – |" in lines
    assert "| **Overall** |  | **4.00 ± 2.00** | **25.0** | **–** | **–** |" in lines
    assert "| successes / true targets | 3/4 | 0/0 |" in lines
    assert "| attempts ended / failed / not run | 2 / 0 / 0 | 1 / 1 / 1 |" in lines
    assert "| contact force mean ± SD (N) | 3.50 ± 1.32 | – |" in lines
    assert "- pos attempt 0: failed in needles: NeedleError: stuck" in lines


def test_every_output_is_written_and_the_page_is_self_contained(
        folders: list[AttemptSpec], tmp_path: Path) -> None:
    options = CompareOptions(profiles=("imp", "pos"), attempts=2, out_dir=tmp_path)
    summary, paths = write_outputs(options, folders)
    assert sorted(p.name for p in paths.values()) == sorted(OUTPUTS)
    assert json.loads(paths["summary.json"].read_text()) == summary
    rows = list(csv.DictReader(io.StringIO(paths["attempts.csv"].read_text())))
    assert [(r["profile"], r["attempt"], r["status"]) for r in rows] == [
        ("imp", "0", "completed"), ("pos", "0", "failed"), ("imp", "1", "completed"),
        ("pos", "1", "not_run")]
    assert rows[0]["mean_error_mm"] == "5.000" and rows[0]["successes"] == "2"
    for png in ("errors.png", "force.png"):
        assert paths[png].read_bytes().startswith(b"\x89PNG")
    scan = scan_page(paths["compare.html"])
    assert scan.problems == []
    assert len(scan.images) == 2
    page = paths["compare.html"].read_text()
    assert "NeedleError: stuck" in page and "601.0, 10.0, 41.0" in page


def test_the_page_loads_in_a_browser(folders: list[AttemptSpec], tmp_path: Path) -> None:
    options = CompareOptions(profiles=("imp", "pos"), attempts=2, out_dir=tmp_path)
    _, paths = write_outputs(options, folders)
    seen = assert_page_loads(paths["compare.html"], min_images=2)
    assert seen.title == "Comparison: imp vs pos"


def test_randomised_phantoms_keep_their_targets_apart(tmp_path: Path) -> None:
    specs = [AttemptSpec(profile="/p/a.yaml", name="a", index=i, seed=i, phantom_seed=i % 2,
                         sets=(), run_dir=str(tmp_path / str(i))) for i in range(2)]
    for s, err in zip(specs, (1.0, 3.0), strict=True):
        write_attempt(Path(s.run_dir), s.as_json(), [result(0, 0, err, True, T0)], {0: 5.0},
                      [0], None, (1, 1))
    rows = summarise(specs, collect(specs), phantoms=2)["profiles"][0]["per_target"]
    assert [(r["target"], r["mean_error_mm"]) for r in rows] == [("p0/T1", 1.0), ("p1/T1", 3.0)]


def test_an_error_without_a_message_is_listed(tmp_path: Path) -> None:
    spec = AttemptSpec(profile="/p/a.yaml", name="a", index=0, seed=0, phantom_seed=None,
                       sets=(), run_dir=str(tmp_path / "0"))
    Path(spec.run_dir).mkdir()
    (Path(spec.run_dir) / "attempt.json").write_text(json.dumps(
        {**spec.as_json(), "status": "error", "failed_step": None, "error_type": "OSError",
         "error": "", "wall_s": 0.0}))
    summary = summarise([spec], collect([spec]), phantoms=None)
    assert summary["profiles"][0]["attempts_failed"] == 1
    assert "- a attempt 0: error: OSError: " in table_md(summary).splitlines()


def test_a_target_is_a_true_lesion_of_the_phantom_the_attempt_ran_on(tmp_path: Path) -> None:
    # The simulated phantom draws its targets from the run's seed: label 0 of seed 0 and
    # label 0 of seed 1 are different lesions 30 mm apart, while under both modes seed 0's
    # label 0 is one target (its centre moved 1 mm by the deformation).
    specs = [AttemptSpec(profile=f"/p/{n}.yaml", name=n, index=i, seed=i, phantom_seed=None,
                         sets=(), run_dir=str(tmp_path / n / str(i)))
             for i in range(2) for n in ("a", "b")]
    where = {("a", 0): T0, ("b", 0): (601.0, 10.0, 40.0), ("a", 1): (630.0, 10.0, 40.0),
             ("b", 1): (630.0, 10.0, 40.0)}
    for s in specs:
        write_attempt(Path(s.run_dir), s.as_json(), [result(0, 0, 1.0 + s.index, True,
                                                            where[s.name, s.index])],
                      {0: 5.0}, [0], None, (1, 1))
    a, b = summarise(specs, collect(specs), phantoms=None)["profiles"]
    assert [(t["target"], t["seeds"], t["mean_error_mm"]) for t in a["per_target"]] == \
        [("T1", [0], 1.0), ("T2", [1], 2.0)]
    assert [t["target"] for t in b["per_target"]] == ["T1", "T2"]
