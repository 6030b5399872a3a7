"""Shared fixtures: a registry with the built-in plugins plus the test fakes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from autobiopsy import components
from autobiopsy.components import Registry
from tests import fakes

pytest_plugins = ["autobiopsy.testing.fixtures"]

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def registry() -> Iterator[Registry]:
    """Built-in plugins + the fakes, installed as the process-wide registry; without the
    ``report`` observer (report.html costs ~1 s of CPU per run; tests/reporting tests it)."""
    saved = components._default
    reg = Registry(plugins=[fakes], blocked=["report"])
    components._default = reg
    fakes.JOURNAL.clear()
    yield reg
    components._default = saved


@pytest.fixture
def write_profile(tmp_path: Path) -> Any:
    """Write a profile dict (or YAML text) to a file and return its path."""
    def write(data: dict[str, Any] | str, name: str = "profile.yaml") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
        return path
    return write
