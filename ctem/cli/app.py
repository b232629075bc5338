"""The typer application that every command module adds its commands to."""

from __future__ import annotations

import typer

from ctem.console import set_quiet


class _Group(typer.core.TyperGroup):
    """The root group: each command's first sentence in full in ``ctem --help`` (wrapped, not cut with "...")."""

    def format_commands(self, ctx, formatter) -> None:
        rows = [(name, cmd.get_short_help_str(10_000)) for name in self.list_commands(ctx)
                if (cmd := self.get_command(ctx, name)) is not None and not cmd.hidden]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


app = typer.Typer(
    name="ctem",
    cls=_Group,
    help="CTEM: rover recordings to a terrain segmentation dataset, networks and terrain properties.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # click's plain help: it wraps at any width and never cuts an option's name (rich does)
)


@app.callback()
def _root(
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars or informational output."),
) -> None:
    set_quiet(quiet)
