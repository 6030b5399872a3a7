"""What the device benchmarks share: latency statistics in milliseconds, and the common end of
a run (failures to stderr, the figures as JSON, the exit status).

Not a benchmark itself (the leading underscore keeps it out of ``tests/test_benchmarks.py``'s
list of scripts). Each script puts this folder on ``sys.path`` before importing it, so the
import works both as ``python benchmarks/X.py`` and when a test loads a script by path.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["finish", "stats_ms"]


def stats_ms(samples: Sequence[float]) -> dict[str, float]:
    """Median and 95th percentile of ``samples`` (seconds) in milliseconds, and their count."""
    a = np.asarray(samples, dtype=float) * 1000.0
    return {"median_ms": round(float(np.median(a)), 4),
            "p95_ms": round(float(np.percentile(a, 95)), 4), "n": len(samples)}


def finish(data: dict[str, Any], failures: Sequence[str], json_path: Path | None) -> int:
    """Print each failed criterion to stderr as ``FAIL <what>``, write ``data`` to
    ``json_path`` when one is given (strict JSON: no NaN or infinity), and return the exit
    status: 1 when anything failed, else 0."""
    for failure in failures:
        print("FAIL", failure, file=sys.stderr)
    if json_path is not None:
        json_path.write_text(json.dumps(data, indent=2, allow_nan=False), encoding="utf-8")
    return 1 if failures else 0
