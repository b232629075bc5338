"""``ctem demo``: the whole pipeline on a small synthetic yard."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app


@app.command("demo")
def demo(
    out: Path = typer.Argument(Path("ctem-demo"), help="Folder to create with everything the demo makes."),
    seed: int = typer.Option(0, "--seed", "-s", help="Random seed of the synthetic yard."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Run every stage of ctem on a small synthetic yard (a few minutes on 2 cores)."""
    from ctem.demo import run_demo

    run_demo(out, overwrite=overwrite, seed=seed)
