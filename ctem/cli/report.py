"""``ctem report``: one offline HTML report of collections, datasets, benchmarks and properties folders."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table
from rich.text import Text

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.console import console, is_quiet
from ctem.errors import CtemError
from ctem.report.build import ReportParams, ReportResult


def plain(text: str) -> str:
    """``text`` for the terminal: control characters (an escape sequence in a trial's name) and lone
    surrogates shown as ``\\x1b`` etc., never sent to the terminal as they are."""
    return "".join(c if c.isprintable() or c == " " else ascii(c)[1:-1] for c in str(text))


def show_report(result: ReportResult) -> None:
    """What was written: per input its kind, pages, frames and problems; then the index's path, last."""
    if not is_quiet():
        table = Table(title=f"report {result.out}")
        for col in ("input", "kind", "pages", "frames", "shown", "problems"):
            table.add_column(col, justify="left" if col in ("input", "kind") else "right")
        for s in result.sections:
            table.add_row(Text(plain(s.source)), s.kind, str(len(s.pages)), str(s.frames or ""),
                          str(s.frames_shown or ""), str(len(s.problems)))
        console.print(table)
        for p in result.problems[:20]:
            console.print(Text.assemble(("missing:", "yellow"), " ", plain(p)), soft_wrap=True)
        if len(result.problems) > 20:
            console.print(Text.assemble(("missing:", "yellow"), f" ... {len(result.problems) - 20} more (see the "
                                                                 "report)"))
        console.print(f"{result.files} files, {result.bytes / 1e6:.1f} MB")
    typer.echo(plain(str(result.out / result.index)))


@app.command("report")
def report(
    paths: list[Path] = typer.Argument(..., help="Collections, datasets (build-splits), benchmark folders "
                                                 "(benchmark-models) or properties folders, then OUT: the folder "
                                                 "to create (OUT/index.html)."),
    max_frames: int = option(ReportParams, "max_frames"),
    thumb_width: int = option(ReportParams, "thumb_width"),
    frame_width: int = option(ReportParams, "frame_width"),
    samples_per_split: int = option(ReportParams, "samples_per_split"),
    workers: int | None = option(ReportParams, "workers"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Write an offline HTML report (no server, no network): per trial a timeline of every frame, thumbnails and
    a frame viewer with layer toggles; the dataset's splits; the benchmark's tables; the terrain properties."""
    from ctem.report.build import run_report

    if len(paths) < 2:
        raise CtemError("ctem report needs PATH... OUT: at least one input folder, then the report folder")
    *inputs, out = paths
    params = ReportParams(max_frames=max_frames, thumb_width=thumb_width, frame_width=frame_width,
                          samples_per_split=samples_per_split, workers=workers)
    show_report(run_report(inputs, out, params=params, overwrite=overwrite))
