"""``ctem map``: the terrain map a rover plans on, from labels, ground truth or a network's predictions."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import build, option
from ctem.console import console, is_quiet
from ctem.mapping.params import MapParams


@app.command("map")
def map_command(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    out: Path = typer.Argument(..., help="Output folder: one OUT/<trial>/ per trial (map.h5, map.json, pictures, "
                                         "terrain.ply)."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeatable); default: every trial with "
                                                                "a recording."),
    source: str = option(MapParams, "source"),
    predictions: Path | None = option(MapParams, "predictions"),
    cell: float = option(MapParams, "cell"),
    max_range: float = option(MapParams, "max_range"),
    properties: Path | None = option(MapParams, "properties"),
    ground: str = option(MapParams, "ground"),
    reject_mixed: bool = option(MapParams, "reject_mixed"),
    pictures: bool = option(MapParams, "pictures"),
    every: int = option(MapParams, "every"),
    workers: int = option(MapParams, "workers"),
    cluster: str | None = option(MapParams, "cluster"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing OUT/<trial>/ folders."),
) -> None:
    """Fuse every frame of each trial into a top-down terrain map: classes, height, observations and, with
    --properties, the N and phi mixture per cell."""
    from ctem.mapping.run import run_map

    params = build(MapParams, source=source, predictions=predictions, cell=cell, max_range=max_range,
                   properties=properties, ground=ground, reject_mixed=reject_mixed, pictures=pictures, every=every,
                   workers=workers, cluster=cluster)
    show_map(run_map(collection, out, params=params, trials=trial or None, overwrite=overwrite))


def show_map(report) -> None:
    """The table of a map run (a :class:`ctem.mapping.MapReport`)."""
    if is_quiet():
        return
    table = Table(title=f"terrain maps from {report.source} -> {report.out}")
    for col in ("trial", "frames", "ground", "cell (m)", "grid", "observed", ">= 3 frames", "labelled",
                "height (m)", "N mean", "phi mean"):
        table.add_column(col, justify="left" if col in ("trial", "ground") else "right")
    for t in report.trials:
        h = t.height
        p = t.properties
        table.add_row(t.trial, str(t.frames["used"]), t.ground["method"], f"{t.grid['cell']:g}",
                      f"{t.grid['shape'][1]} x {t.grid['shape'][0]}", str(t.cells["observed"]),
                      str(t.cells["observed_3"]), str(t.cells["labelled"]),
                      "-" if h is None else f"{h['min']:.3f} .. {h['max']:.3f}",
                      "-" if not p or not p["N_mean"] else f"{p['N_mean']['mean']:.3f}",
                      "-" if not p or not p["phi_mean"] else f"{p['phi_mean']['mean']:.1f}")
    console.print(table)
