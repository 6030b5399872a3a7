"""autobiopsy.memory: glibc's malloc told to reuse freed memory, once per process."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                    reason="mallopt is glibc's")
def test_glibc_takes_the_settings_once() -> None:
    code = ("from autobiopsy.memory import keep_freed_memory as k, _done; "
            "assert _done is None; assert k() is True; assert k() is True; "
            "import autobiopsy.memory as m; assert m._done is True")
    subprocess.run([sys.executable, "-c", code], check=True)
