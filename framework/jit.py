"""numba's ``njit`` as the project's compiled kernels use it: machine code cached on disk,
the GIL released, and no failure when the cache has nowhere to go.

``cache=True`` keeps each kernel's machine code in ``__pycache__`` beside its source (or in
the user's cache directory when that is read-only), so only the first process compiles it.
numba raises when it finds no writable place at all (a read-only install with no writable
home); the kernel is then compiled in memory in every process instead, with one warning.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit

__all__ = ["kernel"]

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """``fn`` compiled with ``numba.njit(cache=True, nogil=True)``, uncached if numba finds no
    cache directory."""
    try:
        return cast(F, njit(cache=True, nogil=True)(fn))
    except RuntimeError as exc:  # numba found no cache locator for this file
        log.warning("numba cannot cache %s (%s): compiled in memory each run",
                    fn.__qualname__, exc)
        return cast(F, njit(nogil=True)(fn))
