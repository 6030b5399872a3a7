"""Each benchmark runs once on its tiny setting and writes its JSON, so none of them rots."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (ROOT / "benchmarks").glob("*.py") if not p.name.startswith("_"))


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_benchmark_runs_tiny(script, tmp_path):
    out = tmp_path / "out.json"
    res = subprocess.run([sys.executable, str(script), "--tiny", "--json", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.strip(), "a benchmark must print its table"
    data = json.loads(out.read_text())
    assert data, "the JSON must hold the figures"
