"""Keep freed heap memory in the process for reuse (glibc malloc), for the run's speed.

A run allocates and frees arrays of 1–30 MB all the time (rendered frames, the compounded
volume's grids, the renderer's temporaries). glibc serves blocks above its mmap threshold
(dynamic, 128 kB at first) with fresh ``mmap`` pages and returns freed heap tops to the
kernel above its trim threshold, so the same sizes come back as new pages, zeroed and
faulted in one by one at their first touch. In the virtual machines the project runs on, a
first touch is expensive: ``autobiopsy run profiles/sim-impedance.yaml`` spent ~1 s of
its export step faulting in the volume's grids, and ~2–4 s of CPU over the whole run
(docs/results.md, "Speed").

:func:`keep_freed_memory` raises both thresholds (``mallopt``): blocks up to 32 MiB (glibc's
upper bound for the mmap threshold on 64-bit) come from the heap, and the heap is not
trimmed, so freed pages are reused as they are. The cost is the peak heap staying mapped
until the process ends. It changes nothing but where memory comes from; on a C library
without ``mallopt`` (musl, macOS, Windows) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

__all__ = ["keep_freed_memory"]

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 1024 * 1024 * 1024
TOP_PAD_BYTES = 64 * 1024 * 1024

_done: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's malloc to reuse freed memory (module docstring), once per process.

    Returns:
        Whether the C library took the settings (False off glibc).
    """
    global _done
    if _done is not None:
        return _done
    _done = False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = all(mallopt(param, value) == 1 for param, value in (
        (_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
        (_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
        (_M_TOP_PAD, TOP_PAD_BYTES)))
    if not ok:
        log.debug("mallopt refused a setting: freed memory goes back to the OS as before")
    _done = ok
    return ok
