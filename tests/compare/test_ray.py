"""The Ray executor gives the same ``summary.json`` (and the same runs) as the local one for
the same seeds: the shipped simulated profiles ended after the camera pose, 2 attempts
each, on a local Ray started by the test (2 CPUs, usage stats off)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from autobiopsy.compare.plan import CompareOptions
from autobiopsy.compare.run import compare
from tests.compare.helpers import sim_profiles

pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'autobiopsy[ray]'")

RAY_WARNINGS = [  # Ray's own warnings, by name, not the project's
    "ignore::DeprecationWarning:ray.*",
    "ignore::FutureWarning:ray.*",
    "ignore::ResourceWarning",
    "ignore::pytest.PytestUnraisableExceptionWarning",
]


def _steps(run: Path) -> list[tuple[str, str, dict[str, Any]]]:
    """What a run did, without its wall-clock times."""
    report = json.loads((run / "report.json").read_text())
    return [(s["step"], s["status"], s["summary"]) for s in report["steps"]]


@pytest.mark.slow
@pytest.mark.filterwarnings(*RAY_WARNINGS)
def test_ray_equals_local(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    profiles = tuple(map(str, sim_profiles(tmp_path, stop_after="camera_pose")))
    local = compare(CompareOptions(profiles=profiles, attempts=2, out_dir=tmp_path / "local"))
    import ray

    assert not ray.is_initialized()
    remote = compare(CompareOptions(profiles=profiles, attempts=2, out_dir=tmp_path / "ray"),
                     executor="ray", ray_num_cpus=2)
    assert not ray.is_initialized(), "the local Ray started for the call is stopped"
    assert remote.ran == 4
    assert remote.summary == local.summary
    assert (tmp_path / "ray" / "summary.json").read_text() == \
        (tmp_path / "local" / "summary.json").read_text()
    for p in remote.summary["profiles"]:
        assert (p["attempts_ended"], p["attempts_failed"]) == (2, 0)
    # the runs themselves: the same steps with the same results, run elsewhere
    for run in sorted((tmp_path / "local" / "attempts").glob("*/*")):
        twin = tmp_path / "ray" / "attempts" / run.parent.name / run.name
        assert _steps(twin) == _steps(run)
        assert json.loads((twin / "attempt.json").read_text())["pid"] != os.getpid()
