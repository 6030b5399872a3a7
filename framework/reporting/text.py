"""Short text renderings of a run's facts, shared by the terminal table and ``report.html``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["brief_summary"]


def brief_summary(summary: Mapping[str, Any], limit: int = 120) -> str:
    """A one-line rendering of a step summary (``key=value, ...``; the ``components`` entry
    left out), floats to 3 significant digits, cut to ``limit`` characters with ``...``."""
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) + "}"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return str(v)

    text = ", ".join(f"{k}={fmt(v)}" for k, v in summary.items() if k != "components")
    return text if len(text) <= limit else text[:limit - 3] + "..."
