"""``ctem demo``: the whole pipeline on a small synthetic yard, each stage's table as it finishes."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.console import console, info, is_quiet
from ctem.demo import DemoParams


def show_stage(stage) -> None:
    """Render a finished stage of the demo (a :class:`ctem.demo.DemoStage`) as its own command would."""
    from ctem.cli.labels_partial import show_partial
    from ctem.cli.labels_propagate import show_propagation
    from ctem.cli.properties import show_properties, show_routes
    from ctem.cli.seg import show_benchmark
    from ctem.cli.splits import show_splits_report

    r = stage.result
    if stage.key == "calibrate":
        from ctem.cli.calibrate import show_calibration

        show_calibration(r)
    elif stage.key == "propagate":
        show_propagation(r)
    elif stage.key == "review":
        info(f"review round: corrected {sum(len(f) for f in r.corrected.values())} frames of the review queue, "
             f"accuracy x coverage {r.before:.4f} -> {r.after:.4f} ({r.gain:+.4f})", style="bold")
    elif stage.key == "partial":
        show_partial(r)
    elif stage.key == "splits":
        show_splits_report(r)
    elif stage.key == "benchmark":
        show_benchmark(r)
    elif stage.key == "properties":
        show_properties(r["properties"])
        show_routes(r["routes"])
    elif stage.key == "map":
        from ctem.cli.mapping import show_map

        show_map(r)


def show_summary(report) -> None:
    """Every stage with its time and where it wrote, then the HTML report's path, last."""
    if not is_quiet():
        table = Table(title=f"ctem demo: everything is in {report.out}")
        table.add_column("stage")
        table.add_column("seconds", justify="right")
        table.add_column("where")
        for s in report.stages:
            table.add_row(s.name, f"{s.seconds:.1f}", str(s.where))
        console.print(table)
    info(f"learning curve of the toy training: {report.learning_curve}")
    if report.results_command:
        info(f"the figures of docs/results.md (the paper's studies at a stated budget) come from: "
             f"{report.results_command}")
    typer.echo(str(report.page))


@app.command("demo")
def demo(
    out: Path = typer.Argument(Path("ctem-demo"), help="Folder to create with everything the demo makes."),
    trials: int = option(DemoParams, "trials", "-t"),
    frames: int = option(DemoParams, "frames", "-f"),
    height: int = option(DemoParams, "height"),
    width: int = option(DemoParams, "width"),
    epochs: int = option(DemoParams, "epochs"),
    seed: int = option(DemoParams, "seed", "-s"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Run every stage of ctem on a small synthetic yard (a few minutes on 2 cores with the defaults)."""
    from ctem.demo import run_demo

    params = DemoParams(trials=trials, frames=frames, height=height, width=width, epochs=epochs, seed=seed)
    show_summary(run_demo(out, params=params, overwrite=overwrite, on_stage=show_stage))
