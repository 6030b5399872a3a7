"""``benchmarks/end_to_end.py``'s speed figures: wall and CPU medians per step and per run,
against a baseline JSON the script wrote before."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tests.test_benchmarks import load


def fake_run(seed: int, scale: float) -> dict[str, Any]:
    return {"profile": "p", "seed": seed, "status": "completed", "failed_step": None,
            "error_type": None, "error": None, "lesions_found": 1, "targeted": 1, "hits": 1,
            "errors_mm": [0.5], "target_times_s": [10.0], "frames": 5, "frames_in_contact": 5,
            "wall_s": 10.0 * scale + seed, "cpu_s": 6.0 * scale + seed,
            "steps": {"build": {"wall_s": 1.0 * scale, "cpu_s": 0.5 * scale, "device_s": None},
                      "scan": {"wall_s": 4.0 * scale + seed, "cpu_s": 2.0 * scale + seed,
                               "device_s": 60.0}}}


def test_per_step_medians_and_ratios_against_a_baseline(monkeypatch, capsys, tmp_path: Path):
    bench = load("end_to_end")
    before = tmp_path / "before.json"
    monkeypatch.setattr(bench, "run_one", lambda p, s, *_: fake_run(s, 2.0))
    assert bench.main(["--profiles", "p.yaml", "--seeds", "2", "--json", str(before)]) == 0
    saved = json.loads(before.read_text())
    assert saved["summary"][0]["steps"]["scan"] == {"wall_median_s": 8.5, "cpu_median_s": 4.5}
    assert saved["summary"][0]["cpu_median_s"] == 12.5 and len(saved["load_average"]) == 2
    capsys.readouterr()

    monkeypatch.setattr(bench, "run_one", lambda p, s, *_: fake_run(s, 1.0))
    assert bench.main(["--profiles", "p.yaml", "--seeds", "2", "--baseline", str(before)]) == 0
    out = capsys.readouterr().out
    assert "| p | build | 1.00 | 0.50 | 2.00 | 1.00 | 0.50 | 0.50 |" in out
    assert "| p | scan | 4.50 | 2.50 | 8.50 | 4.50 | 0.53 | 0.56 |" in out
    assert "| p | (whole run) | 10.50 | 6.50 | 20.50 | 12.50 | 0.51 | 0.52 |" in out
    assert "load average" in out


def test_runs_without_step_figures_still_summarise(monkeypatch, capsys):
    """Rows from before the step figures existed (no ``cpu_s``/``steps``) print dashes."""
    bench = load("end_to_end")
    row = fake_run(0, 1.0)
    del row["cpu_s"], row["steps"]
    monkeypatch.setattr(bench, "run_one", lambda *_: row)
    assert bench.main(["--profiles", "p.yaml", "--seeds", "1"]) == 0
    assert "| p | (whole run) | 10.00 | - | - | - | - | - |" in capsys.readouterr().out
