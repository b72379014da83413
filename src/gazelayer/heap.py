"""glibc's heap kept for the numerics' large temporaries.

The accurate eye (:mod:`gazelayer.layers`) and the NTF run many FFTs whose temporaries (torch's
own, inside its transforms) are a few MiB each. glibc serves allocations above its mmap threshold
(128 KiB, raised dynamically up to 32 MiB as blocks are freed) with fresh ``mmap`` mappings and
gives them back on ``free``: every call then faults its pages in again. Measured at 256 px, one
thread (``benchmarks/perceive_faults.py``): a built model's accurate ``perceive`` took 7260 minor
page faults and 39-52 ms of CPU; with the thresholds below, 0 faults and 16-17 ms.

:func:`keep_temporaries_in_heap` raises glibc's mmap threshold to :data:`MMAP_THRESHOLD_BYTES`
and its trim threshold to :data:`TRIM_THRESHOLD_BYTES` (``mallopt``), so such temporaries are
reused from the heap. The cost: up to the trim threshold of freed memory stays with the process
instead of going back to the system. The ``gazelayer`` command calls it at start-up; a program
using the library calls it once itself. Nothing else in the package changes process-wide state.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["MMAP_THRESHOLD_BYTES", "TRIM_THRESHOLD_BYTES", "keep_temporaries_in_heap"]

MMAP_THRESHOLD_BYTES = 64 << 20
"""Allocations up to this size (bytes) come from the heap, not from their own mapping."""

TRIM_THRESHOLD_BYTES = 256 << 20
"""Free memory at the heap's top up to this size (bytes) is kept for reuse, not trimmed."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h


def keep_temporaries_in_heap() -> bool:
    """Raise glibc's mmap and trim thresholds (module docstring).

    Returns:
        ``True`` when both were set; ``False`` where the C library is not glibc (macOS, musl,
        Windows: they have no ``mallopt`` or no such options), and then nothing was changed.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)) and bool(
        mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    )
