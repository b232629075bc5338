"""``ctem fit-properties``, ``ctem predict-properties``, ``ctem evaluate-routes``: terrain mechanical properties."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.console import console, is_quiet
from ctem.properties.params import FitParams, InSituConfig, PredictParams, RouteParams


@app.command("fit-properties")
def fit_properties_cmd(
    collection: Path = typer.Argument(..., help="Collection with wheel logs in its recordings."),
    out: Path = typer.Argument(..., help="Output folder: properties.json, histograms.png, estimates.csv."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeat; default: all trials)."),
    label_source: str = option(FitParams, "label_source", "--labels"),
    min_samples: int = option(FitParams, "min_samples"),
    min_sinkage: float = option(InSituConfig, "min_sinkage"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Estimate N and phi per wheel sample (eq. 6), fit a Gaussian per class, write properties.json and Fig. 12."""
    from ctem.properties.fit_collection import fit_properties

    params = FitParams(label_source=label_source, min_samples=min_samples,
                       insitu=InSituConfig(min_sinkage=min_sinkage))
    show_properties(fit_properties(collection, out, params=params, trials=trial or None, overwrite=overwrite))


def show_properties(report) -> None:
    """The tables of a fit (a :class:`ctem.properties.fit_collection.FitReport`): per class, skipped samples."""
    if is_quiet():
        return
    t = Table(title="terrain properties per class")
    for col in ("class", "source", "samples", "N mu", "N sigma", "phi mu (deg)", "phi sigma (deg)"):
        t.add_column(col, justify="right" if col != "class" else "left")
    for c in report.table.classes:
        t.add_row(c.name, c.source, str(c.samples), f"{c.N_mu:.3f}", f"{c.N_sigma:.3f}", f"{c.phi_mu:.2f}",
                  f"{c.phi_sigma:.2f}")
    console.print(t)
    s = Table(title="skipped wheel samples")
    s.add_column("reason")
    s.add_column("samples", justify="right")
    for reason, n in report.table.meta["data"]["skipped"].items():
        if n:
            s.add_row(reason, str(n))
    console.print(s)


@app.command("predict-properties")
def predict_properties_cmd(
    source: Path = typer.Argument(..., help="A dataset (ctem build-splits) or a collection."),
    out: Path = typer.Argument(..., help="Output folder: maps.h5 and pictures/."),
    model: Path = typer.Option(..., "--model", help="Segmentation checkpoint (checkpoint.pt of ctem train)."),
    properties: Path = typer.Option(..., "--properties", help="properties.json of ctem fit-properties."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Collection: trial id (repeat; default all)."),
    split: list[str] = typer.Option(None, "--split", help="Dataset: split (repeat; default all)."),
    every: int = option(PredictParams, "every"),
    pictures: int = option(PredictParams, "pictures"),
    device: str = option(PredictParams, "device"),
    cluster: str | None = option(PredictParams, "cluster"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Dense mean and std maps of N and phi from the network's class probabilities (eq. 7-9, corrected)."""
    from ctem.properties.predict import predict_properties

    params = PredictParams(every=every, pictures=pictures, device=device, cluster=cluster)
    predict_properties(source, model, properties, out, params=params, trials=trial or None, splits=split or None,
                       overwrite=overwrite)


@app.command("evaluate-routes")
def evaluate_routes_cmd(
    collection: Path = typer.Argument(..., help="Collection with wheel logs (test trials)."),
    model: Path = typer.Option(..., "--model", help="Segmentation checkpoint (checkpoint.pt of ctem train)."),
    properties: Path = typer.Option(..., "--properties", help="properties.json of ctem fit-properties."),
    lookahead: float = option(RouteParams, "lookahead"),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeat; default: all trials)."),
    out: Path = typer.Option(None, "--out", help="Output folder: routes.json, route_<trial>.png (Fig. 14), "
                             "route_samples.csv. Without it, only the table is printed."),
    every: int = option(RouteParams, "every"),
    device: str = option(RouteParams, "device"),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace --out if it exists."),
) -> None:
    """Predicted properties of the route ahead against in-situ estimates; oracle and paper figures beside."""
    from ctem.properties.evaluate import evaluate_routes

    params = RouteParams(lookahead=lookahead, every=every, device=device)
    show_routes(evaluate_routes(collection, model, properties, params=params, trials=trial or None, out=out,
                                overwrite=overwrite))


def show_routes(report) -> None:
    """The route metrics (a :class:`ctem.properties.evaluate.RouteReport`) beside the oracle's and the paper's,
    with their definitions."""
    from ctem.properties.routes import DEFINITIONS, PAPER, PROPERTIES

    if is_quiet():
        return
    t = Table(title=f"route metrics, lookahead {report.lookahead_s} s ({report.counts['pairs']} pairs)")
    for col in ("metric", "network", "oracle (true labels)", "paper"):
        t.add_column(col, justify="right" if col != "metric" else "left")

    def get(block: dict | None, prop: str, key: str) -> str:
        return "-" if block is None else f"{block[prop][key]:.3f}"

    for prop in PROPERTIES:
        t.add_row(f"full-scale error {prop}", get(report.network, prop, "full_scale_error"),
                  get(report.oracle, prop, "full_scale_error"), f"{PAPER['full_scale_error'][prop]:.3f}")
        t.add_row(f"coverage {prop}", get(report.network, prop, "coverage"),
                  get(report.oracle, prop, "coverage"), f"{PAPER['coverage'][prop]:.3f}")
        t.add_row(f"implied coverage {prop}", get(report.network, prop, "implied_coverage"),
                  get(report.oracle, prop, "implied_coverage"), "-")
    console.print(t)
    for name, text in DEFINITIONS.items():
        console.print(f"{name}: {text}", style="dim", soft_wrap=True)
