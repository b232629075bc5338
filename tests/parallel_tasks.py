"""Task functions for tests/test_parallel.py: module-level, so that worker processes (spawned, or Dask's) import
them by name (pytest puts tests/ on sys.path, and spawned children inherit the parent's sys.path)."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import numpy as np

from ctem.errors import CtemError


def square_sum(trial: str, start: int, stop: int, seed: int = 0) -> dict:
    """Deterministic toy work on frames [start, stop) of a trial: plain picklable data back."""
    rng = np.random.default_rng([seed, start, stop])
    x = rng.normal(size=(stop - start, 16))
    return {"trial": trial, "frames": [start, stop], "sum": float((x**2).sum()),
            "digest": hashlib.sha256(x.tobytes()).hexdigest()}


def fail_on(trial: str, start: int, stop: int, bad: int) -> dict:
    """Like :func:`square_sum`, but raises CtemError on frame ``bad``."""
    if start <= bad < stop:
        raise CtemError(f"frame {bad}: field depth is not finite")
    return square_sum(trial, start, stop)


def bug(trial: str, start: int, stop: int) -> None:
    raise ZeroDivisionError("a bug")


def slow_write(folder: str, index: int, seconds: float) -> dict:
    """Write ``part-<index>.bin`` in ``folder`` (under a temporary name, renamed at the end) after sleeping;
    returns the pid that wrote it and the bytes' digest."""
    time.sleep(seconds)
    data = np.random.default_rng(index).bytes(1 << 16)
    tmp = Path(folder) / f".part-{index}.bin.tmp-{os.getpid()}-{os.urandom(4).hex()}"
    tmp.write_bytes(data)
    os.replace(tmp, Path(folder) / f"part-{index}.bin")
    return {"index": index, "pid": os.getpid(), "digest": hashlib.sha256(data).hexdigest()}


def announce_then_sleep(folder: str, index: int, seconds: float) -> int:
    """Write this process's pid to ``folder/pid-<index>``, then sleep (a task to kill)."""
    (Path(folder) / f"pid-{index}").write_text(str(os.getpid()))
    time.sleep(seconds)
    return index


def die(trial: str, start: int, stop: int) -> None:
    """Kill the process running it (a worker lost every time it runs this)."""
    os.kill(os.getpid(), 9)


def environment(key: str) -> str | None:
    return os.environ.get(key)
