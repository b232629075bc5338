"""The one exception type that the command line turns into a clear one-line message and exit code 1, and the
one line an operating-system error becomes."""

from __future__ import annotations

import os
import re
from pathlib import Path


class CtemError(Exception):
    """A user-facing error. The message names the file, frame and field at fault."""


def os_error_message(e: OSError, path: Path | str | None = None) -> str:
    """One line for an operating-system error: ``cannot write PATH: No space left on device`` (HDF5's long
    messages are reduced to the system's words)."""
    text = str(e).strip()
    m = re.search(r"error message = '([^']+)'", text)  # HDF5: "... errno = 28, error message = 'No space ...'"
    if m:
        reason = m.group(1)
    elif e.strerror:
        reason = e.strerror
    elif e.errno:
        reason = os.strerror(e.errno)
    else:
        reason = text.splitlines()[0] if text else type(e).__name__
    target = path if path is not None else e.filename
    return f"cannot write {target}: {reason}" if target is not None else f"cannot write: {reason}"
