"""Command line: a thin typer layer. Each module of this package adds the commands of one stage to ``app``;
each command parses options and calls one library function."""

from __future__ import annotations

import importlib
import os
import signal
import sys

from ctem import interrupts
from ctem.cli.app import app
from ctem.cli.options import flag
from ctem.console import error
from ctem.errors import CtemError
from ctem.io.atomic import os_error_message
from ctem.io.hdf5 import abandoned_files
from ctem.stage import ParamError

# command modules register themselves on import, one per stage, in the pipeline's order (as --help lists them)
STAGES = ("synth", "imports", "labels_propagate", "calibrate", "labels_partial", "annotation", "splits", "seg",
          "studies", "properties", "mapping", "report", "demo")
for _stage in STAGES:
    importlib.import_module(f"ctem.cli.{_stage}")

__all__ = ["app", "main", "run"]


def main(argv: list[str] | None = None) -> int:
    """Run the app; a CtemError (a ParamError shown as its option) or an OSError becomes one red line and exit
    code 1; SIGINT and SIGTERM become ``error: interrupted`` and 130 or 143 (:mod:`ctem.interrupts`: the handlers
    are installed for the call and the previous ones put back after it)."""
    previous = interrupts.install()
    try:
        app(args=argv, standalone_mode=False)
    except interrupts.Interrupted as e:
        error("interrupted")
        return e.code
    except ParamError as e:  # the parameter as the option that set it
        error(e.render(flag(e.param)))
        return 1
    except CtemError as e:
        error(str(e))
        return 1
    except OSError as e:  # a file system that refuses (full, read-only, a file in the way) outside the writers
        error(os_error_message(e))
        return 1
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except SystemExit as e:  # typer/click exit codes
        return int(e.code or 0)
    except Exception as e:
        # usage errors of typer's (vendored) click: print them the click way, exit 2
        if callable(getattr(e, "show", None)) and isinstance(getattr(e, "exit_code", None), int):
            e.show()
            return e.exit_code
        if type(e).__name__ == "Abort":  # click's answer to a KeyboardInterrupt outside the main thread's handler
            if isinstance(e.__context__, KeyboardInterrupt):
                error("interrupted")
                return 130
            return 1
        raise
    finally:
        interrupts.restore(previous)
    return 0


def run() -> None:
    """The ``ctem`` command: :func:`main`, then the exit. Where an HDF5 file was abandoned after its disk failed
    (:mod:`ctem.io.hdf5`), the process ends without the library's shutdown, which would crash on it."""
    try:
        code = main()
        for s in (signal.SIGINT, signal.SIGTERM):  # the outcome is decided and said: a late signal changes nothing
            signal.signal(s, signal.SIG_IGN)
    except interrupts.Interrupted as e:  # a signal in the instant between main's end and the line above
        error("interrupted")
        code = e.code
    if abandoned_files():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
