"""The C allocator of ctem's own processes: freed frame-sized memory kept for the next frame, not handed back.

A stage allocates and frees dozens of frame-sized arrays a frame (at 960x540 a float32 map is 2 MB: depths,
coordinates, masks, OpenCV's buffers). glibc's ``malloc`` serves a block above its mmap threshold (128 KiB at
first, raised as such blocks are freed) with fresh pages from the kernel and unmaps it when freed, and returns
the heap's free top to the kernel above its trim threshold: every frame then pays the kernel anew for zeroed
pages. Measured on the realistic yard at 960x540 (``propagate-labels``, one key, 78 targets, two frame threads):
350-520 thousand minor page faults and 1.3-2.0 s of the run's 11-12 s of CPU in the kernel; with the thresholds
below 63 thousand faults, 0.45 s in the kernel, the run 10-20 % shorter, the peak memory the same (300 MB).

:func:`keep_freed_memory` sets the mmap threshold to ``MMAP_THRESHOLD`` (glibc's largest: blocks up to 32 MiB
come from the heap and are reused) and the trim threshold to ``TRIM_THRESHOLD`` (up to that much free memory at
the heap's top is kept). The command line calls it when it starts, and so does every worker of a local process
pool (:mod:`ctem.parallel`); a Dask cluster's workers are the cluster's processes, and as a library ctem leaves
the host process's allocator alone. Elsewhere than glibc (macOS, musl, Windows), or where the user has chosen the
thresholds (``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` in the environment, as glibc reads them),
nothing changes. The user's environment is the one this module finds when it is first imported (the command
imports it first thing): Dask's nanny later writes its own ``MALLOC_TRIM_THRESHOLD_`` into the process's
environment for its workers, and a local pool started after that is told what the user's environment held, not
what Dask added.

This module imports only the standard library: the entry point calls it before the command line's heavy imports.
"""

from __future__ import annotations

import ctypes
import os

MMAP_THRESHOLD = 32 << 20
"""Blocks of at most this many bytes come from the heap, not from their own pages (glibc's largest value)."""
TRIM_THRESHOLD = 64 << 20
"""Free memory at the heap's top is handed back to the kernel only beyond this many bytes (glibc: 128 KiB at
first, then twice the mmap threshold): a few frames' arrays at 1280x720, far below a stage's peak."""
ENVIRONMENT = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")
"""glibc's own settings of the two thresholds: where either is set, the user's choice stands."""

USER_SET = any(name in os.environ for name in ENVIRONMENT)
"""Whether the user's environment chose either threshold (read once, when this module is first imported)."""

_M_TRIM_THRESHOLD = -1  # glibc's malloc.h
_M_MMAP_THRESHOLD = -3
_applied: bool | None = None


def glibc() -> bool:
    """Whether this process runs on glibc (the only C library whose ``mallopt`` takes these settings)."""
    try:
        return (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    except (AttributeError, ValueError, OSError):
        return False


def keep_freed_memory(user_set: bool | None = None) -> bool:
    """Set glibc's mmap and trim thresholds to ``MMAP_THRESHOLD`` and ``TRIM_THRESHOLD`` for this process (once);
    True where they were set, False where nothing changed (not glibc, or the user chose them). ``user_set``:
    whether the user's environment sets them (default ``USER_SET``; a worker is told its parent's)."""
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if not glibc() or (USER_SET if user_set is None else user_set):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _applied = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _applied


__all__ = ["ENVIRONMENT", "MMAP_THRESHOLD", "TRIM_THRESHOLD", "USER_SET", "glibc", "keep_freed_memory"]
