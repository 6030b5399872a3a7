"""The dependency rules that keep stages swappable (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RULES = {
    "framework": ("autobiopsy.plugins", "autobiopsy.hardware"),
    "plugins": ("autobiopsy.hardware",),
    "hardware": ("autobiopsy.plugins",),
}


def imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


@pytest.mark.parametrize("folder", sorted(RULES))
def test_folder_respects_its_import_rules(folder):
    bad = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        for line, mod in imports(path):
            if any(mod == f or mod.startswith(f + ".") for f in RULES[folder]):
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {mod}")
    assert not bad, "\n".join(bad)
