"""Light commands import nothing heavy: ``autobiopsy validate`` (every shipped profile),
``autobiopsy plugins`` and ``plugins --hooks`` run without OpenCV, Open3D, PyBullet,
scikit-learn, pinocchio, SciPy or any device SDK (each costs 0.3–2 s to import; speed figures
in docs/results.md, "Speed"). Checked on the real command in a subprocess with
``python -X importtime``, which lists every module the process imported (not a timed test)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from autobiopsy.components import Registry

ROOT = Path(__file__).resolve().parents[1]
PROFILES = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "profiles").glob("*.yaml"))

HEAVY = frozenset({
    "open3d", "pybullet", "sklearn", "cv2", "pinocchio", "pyrealsense2", "scipy",
    "matplotlib", "skimage", "nibabel", "ray", "selenium", "pyigtl", "dynamixel_sdk", "numba",
})
"""Top-level packages a light command must not import."""


def imported_packages(importtime_stderr: str) -> set[str]:
    """Top-level package names of every module in ``python -X importtime`` output."""
    names = set()
    for line in importtime_stderr.splitlines():
        if line.startswith("import time:") and line.count("|") == 2:
            name = line.rsplit("|", 1)[1].strip()
            if name != "imported package":
                names.add(name.split(".")[0])
    return names


def run_light(*args: str) -> set[str]:
    """Run ``autobiopsy ARGS`` with ``-X importtime``; the top-level packages it imported."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    res = subprocess.run([sys.executable, "-X", "importtime", "-m", "autobiopsy.cli", *args],
                         capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    out_lines = [ln for ln in res.stderr.splitlines() if not ln.startswith("import time:")]
    assert res.returncode == 0, res.stdout + "\n".join(out_lines)
    return imported_packages(res.stderr)


def test_imported_packages_parses_importtime() -> None:
    text = ("import time: self [us] | cumulative | imported package\n"
            "import time:       120 |        300 |   cv2.mat_wrapper\n"
            "import time:        50 |        900 | cv2\nsome other line\n")
    assert imported_packages(text) == {"cv2"}


def test_validate_imports_nothing_heavy() -> None:
    assert PROFILES, "no profiles found"
    heavy = run_light("validate", *PROFILES) & HEAVY
    assert not heavy, f"autobiopsy validate {' '.join(PROFILES)} imported {sorted(heavy)}"


@pytest.mark.parametrize("args", [("plugins",), ("plugins", "--hooks")])
def test_plugins_imports_nothing_heavy(args: tuple[str, ...]) -> None:
    heavy = run_light(*args) & HEAVY
    assert not heavy, f"autobiopsy {' '.join(args)} imported {sorted(heavy)}"


def test_builtin_components_are_declared_by_reference() -> None:
    """Every built-in component names its config and factory lazily (or by a light factory
    in its plugin.py), so that the registry itself imports no implementation module."""
    eager = []
    for c in Registry().components():
        if c.distribution != "autobiopsy":
            continue
        spec = c.spec
        if not isinstance(spec._config, str):
            eager.append(f"{c.plugin}: {spec.kind} {spec.name} config")
        factory = spec._factory
        if not isinstance(factory, str) and not factory.__module__.endswith(".plugin"):
            eager.append(f"{c.plugin}: {spec.kind} {spec.name} factory")
    assert not eager, eager


def test_profile_schema_knows_the_engine_steps() -> None:
    from autobiopsy.engine.steps import step_names
    from autobiopsy.profiles.schema import WORKFLOW_STEPS

    assert list(WORKFLOW_STEPS) == step_names()
