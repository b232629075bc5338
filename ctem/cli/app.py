"""The typer application that every command module adds its commands to."""

from __future__ import annotations

import typer

from ctem.console import set_quiet

app = typer.Typer(
    name="ctem",
    help="CTEM: rover recordings to a terrain segmentation dataset, networks and terrain properties.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars or informational output."),
) -> None:
    set_quiet(quiet)
