"""``compare`` end to end on the test fakes, in this process (``--workers 1``): the outputs,
resuming, failed and interrupted attempts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

import autobiopsy.engine
from autobiopsy.compare.plan import ATTEMPT_FILE, CompareOptions
from autobiopsy.compare.run import OUTPUTS, compare
from autobiopsy.components import Registry
from autobiopsy.errors import Interrupted
from tests import fakes
from tests.compare.helpers import fake_profiles


def options(profiles: list[Path], out: Path, attempts: int = 3, **kw: Any) -> CompareOptions:
    return CompareOptions(profiles=tuple(str(p) for p in profiles), attempts=attempts,
                          out_dir=out, **kw)


def test_three_attempts_of_two_profiles_write_every_output(registry: Registry,
                                                           tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    res = compare(options(fake_profiles(tmp_path), out))
    assert (res.ran, res.skipped) == (6, 0)
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0, name
    for name in ("fake-a", "fake-b"):
        for i in range(3):
            run = out / "attempts" / name / str(i)
            report = json.loads((run / "report.json").read_text())
            # attempt i runs with seed i under every profile
            assert (report["profile"], report["seed"], report["status"]) == (name, i,
                                                                              "completed")
            assert json.loads((run / ATTEMPT_FILE).read_text())["status"] == "completed"
    for p in res.summary["profiles"]:
        assert (p["attempts"], p["attempts_ended"], p["attempts_failed"]) == (3, 3, 0)
        assert p["targets_attempted"] == 3  # the fakes find one lesion per run
        assert p["mean_error_mm"] == pytest.approx(2.0)  # FakeEvaluator's 2 mm
    assert json.loads((out / "summary.json").read_text()) == res.summary


def test_a_rerun_does_no_work_and_more_attempts_extend(registry: Registry,
                                                       tmp_path: Path) -> None:
    profiles, out = fake_profiles(tmp_path), tmp_path / "cmp"
    first = compare(options(profiles, out))
    fakes.JOURNAL.clear()
    again = compare(options(profiles, out))
    assert (again.ran, again.skipped) == (0, 6)
    assert fakes.JOURNAL == []  # nothing was built, nothing moved
    assert again.summary == first.summary
    more = compare(options(profiles, out, attempts=4))
    assert (more.ran, more.skipped) == (2, 6)
    assert more.summary["profiles"][0]["attempts"] == 4


def test_a_half_written_attempt_is_redone(registry: Registry, tmp_path: Path) -> None:
    profiles, out = fake_profiles(tmp_path), tmp_path / "cmp"
    compare(options(profiles, out, attempts=2))
    half = out / "attempts" / "fake-b" / "1"
    (half / ATTEMPT_FILE).unlink()  # as a run killed before its end leaves it
    (half / "report.json").write_text('{"status": "runn')
    res = compare(options(profiles, out, attempts=2))
    assert (res.ran, res.skipped) == (1, 3)
    assert json.loads((half / "report.json").read_text())["status"] == "completed"
    assert res.summary["profiles"][1]["attempts_ended"] == 2


def test_failed_attempts_are_counted_never_dropped(registry: Registry, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    # fake-b's clusterer fails every run; fake-a's attempt 1 raises before its run starts
    profiles = fake_profiles(tmp_path, b_params={"clusterer": {"fail": True}})
    real_run = autobiopsy.engine.Engine.run

    def run(self: Any) -> Any:
        if self.profile.name == "fake-a" and self.profile.seed == 1:
            raise RuntimeError("worker lost its disk")
        return real_run(self)

    monkeypatch.setattr(autobiopsy.engine.Engine, "run", run)
    out = tmp_path / "cmp"
    res = compare(options(profiles, out))
    a, b = res.summary["profiles"]
    assert (a["attempts"], a["attempts_ended"], a["attempts_failed"]) == (3, 3, 1)
    assert a["failed"][0]["attempt"] == 1 and a["failed"][0]["status"] == "error"
    assert a["failed"][0]["error"] == "worker lost its disk"
    assert (b["attempts_failed"], b["targets_attempted"]) == (3, 0)
    assert {f["failed_step"] for f in b["failed"]} == {"clustering"}
    table = (out / "table.md").read_text()
    assert "fake-a attempt 1: error: RuntimeError: worker lost its disk" in table
    assert table.count("fake-b attempt") == 3
    # a failed attempt has ended: a rerun does not retry it
    assert compare(options(profiles, out)).ran == 0


def test_an_interrupted_attempt_stops_the_comparison_and_is_redone(
        registry: Registry, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    stopped = fake_profiles(tmp_path, b_params={"clusterer": {"fail": True, "interrupt": True}})
    with pytest.raises(Interrupted):
        compare(options(stopped, out, attempts=2))
    # attempt 0 of fake-a ran, fake-b's was interrupted: no outcome, so it is pending
    assert (out / "attempts" / "fake-a" / "0" / ATTEMPT_FILE).exists()
    assert not (out / "attempts" / "fake-b" / "0" / ATTEMPT_FILE).exists()
    assert not (out / "attempts" / "fake-a" / "1").exists()
    fine = fake_profiles(tmp_path)  # the same names, now without the interruption
    res = compare(options(fine, out, attempts=2))
    assert (res.ran, res.skipped) == (3, 1)


def test_report_only_runs_nothing_and_counts_what_is_missing(registry: Registry,
                                                              tmp_path: Path) -> None:
    profiles, out = fake_profiles(tmp_path), tmp_path / "cmp"
    compare(options(profiles, out, attempts=1))
    fakes.JOURNAL.clear()
    res = compare(options(profiles, out, attempts=2), report_only=True)
    assert fakes.JOURNAL == [] and res.ran == 0
    assert [(p["attempts_ended"], p["attempts_not_run"]) for p in res.summary["profiles"]] \
        == [(1, 1), (1, 1)]
    assert "| attempts ended / failed / not run | 1 / 0 / 1 | 1 / 0 / 1 |" in \
        (out / "table.md").read_text()
    assert "ended so far: fake-a 1, fake-b 1" in (out / "table.md").read_text()
    assert not (out / "attempts" / "fake-a" / "1").exists()
