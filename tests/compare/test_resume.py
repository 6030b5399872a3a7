"""A comparison killed part-way (the command and its two worker processes, SIGKILL) finishes
the rest when run again, and ends as an uninterrupted one does."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from autobiopsy.compare.plan import ATTEMPT_FILE, CompareOptions
from autobiopsy.compare.run import compare
from autobiopsy.components import Registry
from tests.compare.helpers import ROOT, fake_profiles


def test_a_killed_comparison_rerun_finishes_the_rest(registry: Registry,
                                                     tmp_path: Path) -> None:
    # each fake attempt takes ~1 s of wall time (the arm sleeps), so the kill lands mid-way
    profiles = fake_profiles(tmp_path, a_params={"arm": {"sleep_s": 0.05}},
                             b_params={"arm": {"sleep_s": 0.05}})
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.compare.run_fakes_compare", *map(str, profiles),
         "--attempts", "3", "--workers", "2", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    first = out / "attempts" / "fake-a" / "0" / ATTEMPT_FILE
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert first.exists(), proc.stderr.read().decode() if proc.stderr else ""
    os.killpg(proc.pid, signal.SIGKILL)  # the command and its workers, mid-attempt
    proc.wait(timeout=30)
    assert proc.stderr is not None
    proc.stderr.close()
    ended = [p for p in (out / "attempts").glob("*/*") if (p / ATTEMPT_FILE).exists()]
    assert 1 <= len(ended) < 6, "the kill must land part-way"
    pids = {json.loads((p / ATTEMPT_FILE).read_text())["pid"] for p in ended}
    assert proc.pid not in pids  # run by the workers

    opts = CompareOptions(profiles=tuple(map(str, profiles)), attempts=3, out_dir=out)
    res = compare(opts)
    assert (res.ran, res.skipped) == (6 - len(ended), len(ended))
    whole = compare(CompareOptions(profiles=opts.profiles, attempts=3,
                                   out_dir=tmp_path / "whole"))
    assert res.summary == whole.summary
    assert json.loads((out / "summary.json").read_text()) == whole.summary
    for p in res.summary["profiles"]:
        assert (p["attempts_ended"], p["attempts_failed"]) == (3, 0)
