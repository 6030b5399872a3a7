"""Every step records its CPU time next to its wall time (``StepRecord.cpu_s``): on a loaded
machine the wall time grows, the CPU time does not; waiting is not CPU time."""

from __future__ import annotations

from tests.test_engine import run


def test_each_step_has_cpu_time_and_waiting_is_not_counted(registry, write_profile, tmp_path):
    # the fake registration sleeps 0.3 s: wall time, no CPU time
    _, report = run(registry, write_profile, tmp_path, registration={"sleep_s": 0.3})
    assert report.status == "completed", report.error
    for rec in report.steps:
        assert rec.cpu_s is not None and rec.cpu_s >= 0.0, rec
    reg = next(s for s in report.steps if s.step == "registration")
    assert reg.wall_s >= 0.3
    assert reg.cpu_s is not None and reg.cpu_s < reg.wall_s - 0.2
