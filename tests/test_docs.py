"""Every hook and every component kind is documented for plugin authors (as datasette does)."""

from __future__ import annotations

import inspect
from pathlib import Path

from autobiopsy import hookspecs
from autobiopsy.components import KINDS

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_every_hook_is_documented():
    text = (DOCS / "writing-plugins.md").read_text(encoding="utf-8")
    hooks = [n for n, f in inspect.getmembers(hookspecs, inspect.isfunction)
             if n.startswith("autobiopsy_")]
    assert hooks
    missing = [h for h in hooks if f"`{h}" not in text]
    assert not missing, f"undocumented hooks: {missing}"


def test_every_kind_has_a_section():
    text = (DOCS / "writing-plugins.md").read_text(encoding="utf-8")
    missing = [k for k in KINDS if f"### `{k}`" not in text]
    assert not missing, f"kinds without a section in writing-plugins.md: {missing}"


def test_architecture_names_every_kind():
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    assert all(f"`{k}`" in text for k in KINDS)
