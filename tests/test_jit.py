"""autobiopsy.jit.kernel: numba's njit with an on-disk cache, and without one when numba has
nowhere to put it."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

import autobiopsy.jit as jit


def _double(a: np.ndarray) -> np.ndarray:
    return 2.0 * a


def test_a_kernel_is_compiled_and_cached() -> None:
    f = jit.kernel(_double)
    assert np.array_equal(f(np.arange(3.0)), [0.0, 2.0, 4.0])
    assert f.targetoptions.get("nogil") is True
    # the machine code's index beside this file (numba's in-tree cache)
    assert list((Path(__file__).parent / "__pycache__").glob("test_jit._double-*.nbi"))


def test_without_a_cache_directory_the_kernel_is_compiled_in_memory(
        monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    real = jit.njit

    def no_cache(**options: object):  # numba's error when no locator can write
        if options.get("cache"):
            raise RuntimeError("cannot cache function '_double': no locator available")
        return real(**options)

    monkeypatch.setattr(jit, "njit", no_cache)
    with caplog.at_level(logging.WARNING, logger="autobiopsy.jit"):
        f = jit.kernel(_double)
    assert np.array_equal(f(np.arange(3.0)), [0.0, 2.0, 4.0])
    assert "cannot cache _double" in caplog.text
