"""Command line: a thin typer layer. Each module of this package adds the commands of one stage to ``app``;
each command parses options and calls one library function."""

from __future__ import annotations

import importlib
import sys

from rich.markup import escape

from ctem.cli.app import app
from ctem.cli.options import flag
from ctem.console import console
from ctem.errors import CtemError
from ctem.stage import ParamError

# command modules register themselves on import, one per stage, in the pipeline's order (as --help lists them)
STAGES = ("synth", "imports", "labels_propagate", "labels_partial", "splits", "seg", "properties", "demo")
for _stage in STAGES:
    importlib.import_module(f"ctem.cli.{_stage}")

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point: run the app, turn a CtemError into one red line and exit code 1."""
    try:
        app(args=argv, standalone_mode=False)
    except ParamError as e:  # the parameter as the option that set it
        console.print(f"[red]error:[/red] {escape(e.render(flag(e.param)))}", soft_wrap=True)
        return 1
    except CtemError as e:
        console.print(f"[red]error:[/red] {escape(str(e))}", soft_wrap=True)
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
