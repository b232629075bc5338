"""The ``ctem`` command's entry point: the signal handlers first, then the command line.

Importing the command line takes seconds (torch, Open3D, the stage modules); a Ctrl-C or ``kill`` meanwhile must
end in ``error: interrupted`` like one at any later point (:mod:`ctem.interrupts`), not in a traceback. So this
module imports only the standard library, :mod:`ctem.interrupts` and :mod:`ctem.allocator` before it imports
:mod:`ctem.cli`.
"""

from __future__ import annotations

import sys

from ctem.allocator import keep_freed_memory
from ctem.interrupts import Interrupted, install


def run() -> None:
    """The ``ctem`` console script (and ``python -m ctem``)."""
    install()
    keep_freed_memory()  # ctem's own process: frame-sized memory reused, not handed back (ctem.allocator)
    try:
        from ctem.cli import run as run_cli  # after install(): a signal during the heavy imports is ours
    except Interrupted as e:
        sys.stderr.write("error: interrupted\n")
        sys.exit(e.code)
    run_cli()
