"""``ctem fit-properties``, ``ctem predict-properties``, ``ctem evaluate-routes``: terrain mechanical properties."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app


@app.command("fit-properties")
def fit_properties_cmd(
    collection: Path = typer.Argument(..., help="Collection with wheel logs in its recordings."),
    out: Path = typer.Argument(..., help="Output folder: properties.json, histograms.png, estimates.csv."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeat; default: all trials)."),
    labels: str = typer.Option("auto", "--labels", help="Label folder for the class under the wheel: auto, "
                               "labels, annotations or ground_truth (auto: the first that has frames)."),
    min_samples: int = typer.Option(30, "--min-samples", help="Fewer usable samples: the class map's values."),
    min_sinkage: float = typer.Option(1e-3, "--min-sinkage", help="Metres; below it N is unobservable."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Estimate N and phi per wheel sample (eq. 6), fit a Gaussian per class, write properties.json and Fig. 12."""
    from ctem.properties.fit_collection import fit_properties
    from ctem.properties.insitu import InSituConfig

    fit_properties(collection, out, trial or None, labels, min_samples, InSituConfig(min_sinkage=min_sinkage),
                   overwrite=overwrite)


@app.command("predict-properties")
def predict_properties_cmd(
    source: Path = typer.Argument(..., help="A dataset (ctem build-splits) or a collection."),
    out: Path = typer.Argument(..., help="Output folder: maps.h5 and pictures/."),
    model: Path = typer.Option(..., "--model", help="Segmentation checkpoint (checkpoint.pt of ctem train)."),
    properties: Path = typer.Option(..., "--properties", help="properties.json of ctem fit-properties."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Collection: trial id (repeat; default all)."),
    split: list[str] = typer.Option(None, "--split", help="Dataset: split (repeat; default all)."),
    every: int = typer.Option(1, "--every", help="Predict every N-th image or frame."),
    pictures: int = typer.Option(8, "--pictures", help="Fig. 13 pictures for up to this many images."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or auto."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Dense mean and std maps of N and phi from the network's class probabilities (eq. 7-9, corrected)."""
    from ctem.properties.predict import predict_properties

    predict_properties(source, model, properties, out, trial or None, split or None, every, pictures, device,
                       overwrite)


@app.command("evaluate-routes")
def evaluate_routes_cmd(
    collection: Path = typer.Argument(..., help="Collection with wheel logs (test trials)."),
    model: Path = typer.Option(..., "--model", help="Segmentation checkpoint (checkpoint.pt of ctem train)."),
    properties: Path = typer.Option(..., "--properties", help="properties.json of ctem fit-properties."),
    lookahead: float = typer.Option(3.0, "--lookahead", help="Seconds of the route ahead to score per frame."),
    trial: list[str] = typer.Option(None, "--trial", "-t", help="Trial id (repeat; default: all trials)."),
    out: Path = typer.Option(None, "--out", help="Output folder: routes.json, route_<trial>.png (Fig. 14), "
                             "route_samples.csv. Without it, only the table is printed."),
    every: int = typer.Option(1, "--every", help="Use every N-th frame."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or auto."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace --out if it exists."),
) -> None:
    """Predicted properties of the route ahead against in-situ estimates; oracle and paper figures beside."""
    from ctem.properties.evaluate import evaluate_routes

    evaluate_routes(collection, model, properties, lookahead, trial or None, out, every, device=device,
                    overwrite=overwrite)
