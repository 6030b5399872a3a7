"""Mistakes in the input of ``autobiopsy compare`` are one line each, exit code 2, no
traceback, and nothing runs."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from autobiopsy.cli import main
from autobiopsy.components import Registry
from tests.compare.helpers import fake_profiles


def run_cli(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(main, ["compare", *args])
    return res.exit_code, res.output


@pytest.mark.parametrize(("args", "message"), [
    (["nope-such-profile", "--attempts", "2"], "nope-such-profile"),
    (["{a}", "--attempts", "0"], "--attempts: must be at least 1 (got 0)"),
    (["{a}", "--attempts", "2", "--executor", "ray", "--address", "nonsense"],
     "--address nonsense: expected auto, HOST:PORT or ray://HOST:PORT"),
    (["{a}", "--attempts", "2", "--executor", "ray", "--address", "127.0.0.1:9"],
     "--address 127.0.0.1:9: no Ray cluster answers there"),
    (["{a}", "--attempts", "2", "--address", "127.0.0.1:6379"],
     "--address: only with --executor ray"),
    (["{a}", "{a}", "--attempts", "2"], "its name 'fake-a' is that of"),
    (["{a}", "--attempts", "2", "--phantoms", "2"], "world.params.phantom_seed"),
    (["{a}", "--attempts", "2", "--workers", "0"], "--workers: must be at least 1"),
    (["{a}", "--attempts", "2", "--set", "nokey"], "--set"),
])
def test_bad_input_is_one_line(registry: Registry, tmp_path: Path, args: list[str],
                               message: str) -> None:
    a, _ = fake_profiles(tmp_path)
    out = tmp_path / "cmp"
    code, text = run_cli(*[x.format(a=a) for x in args], "--out", str(out))
    assert code == 2, text
    assert message in text
    assert "Traceback" not in text
    errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and errors[0] == text.strip().splitlines()[0], text
    assert not (out / "attempts").exists()


def test_a_folder_of_another_comparison_is_refused(registry: Registry, tmp_path: Path) -> None:
    a, b = fake_profiles(tmp_path)
    out = tmp_path / "cmp"
    code, text = run_cli(str(a), str(b), "--attempts", "1", "--out", str(out))
    assert code == 0, text
    assert "2 attempt(s) run, 0 already ended" in text
    code, text = run_cli(str(a), str(b), "--attempts", "1", "--out", str(out),
                         "--set", "seed=3")
    assert code == 2
    assert text.strip() == (f"error: --out {out}: holds a comparison with other sets "
                            "(compare.json); choose another folder or repeat its parameters")
