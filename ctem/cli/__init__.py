"""Command line: a thin typer layer. Each module of this package adds the commands of one stage to ``app``;
each command parses options and calls one library function."""

from __future__ import annotations

import sys

from ctem.cli import demo as _demo  # noqa: F401
from ctem.cli import imports as _imports  # noqa: F401
from ctem.cli import labels_partial as _labels_partial  # noqa: F401
from ctem.cli import labels_propagate as _labels_propagate  # noqa: F401
from ctem.cli import properties as _properties  # noqa: F401
from ctem.cli import seg as _seg  # noqa: F401
from ctem.cli import splits as _splits  # noqa: F401

# command modules register themselves on import: one line per stage
from ctem.cli import synth as _synth  # noqa: F401
from ctem.cli.app import app
from ctem.console import console
from ctem.errors import CtemError

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: run the app, turn a CtemError into one red line and exit code 1."""
    try:
        app(args=argv, standalone_mode=False)
    except CtemError as e:
        console.print(f"[red]error:[/red] {e}", soft_wrap=True)
        return 1
    except KeyboardInterrupt:
        console.print("[red]interrupted[/red]")
        return 130
    except SystemExit as e:  # typer/click exit codes
        return int(e.code or 0)
    except Exception as e:
        # usage errors of typer's (vendored) click: print them the click way, exit 2
        if callable(getattr(e, "show", None)) and isinstance(getattr(e, "exit_code", None), int):
            e.show()
            return e.exit_code
        if type(e).__name__ == "Abort":
            return 1
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
