"""``ctem calibrate``: the camera-to-body extrinsic and the clock offset from the recording itself."""

from __future__ import annotations

from pathlib import Path

import typer

from ctem.cli.app import app
from ctem.cli.options import build, option
from ctem.labels.calibrate.params import CalibrateParams


@app.command("calibrate")
def calibrate(
    collection: Path = typer.Argument(..., help="Collection folder."),
    trial: list[str] = typer.Option(None, "--trial", help="Trial(s) of one rig, pooled (repeatable; default: all "
                                    "with a recording)."),
    extrinsic: bool = typer.Option(False, "--extrinsic", help="Estimate T_body_camera (with --clock: both; "
                                   "neither: both)."),
    clock: bool = typer.Option(False, "--clock", help="Estimate the clock offset (with --extrinsic: both)."),
    search_mm: float = option(CalibrateParams, "search_mm"),
    search_deg: float = option(CalibrateParams, "search_deg"),
    search_s: float = option(CalibrateParams, "search_s"),
    max_dt: float = option(CalibrateParams, "max_dt"),
    points: int = option(CalibrateParams, "points"),
    max_frames: int = option(CalibrateParams, "max_frames"),
    max_pairs: int = option(CalibrateParams, "max_pairs"),
    photometric: float = option(CalibrateParams, "photometric"),
    weak: float = option(CalibrateParams, "weak"),
    store: bool = typer.Option(False, "--store", help="Write the estimate into the recordings (atomically; "
                               "refused where a recording changed since the estimate)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an earlier calibrate.json / calibrate.png."),
) -> None:
    """Estimate T_body_camera and the clock offset from depth and colour agreement between nearby frames."""
    from ctem.labels.calibrate import run_calibrate

    both = not (extrinsic or clock)
    params = build(CalibrateParams, extrinsic=extrinsic or both, clock=clock or both, search_mm=search_mm,
                   search_deg=search_deg, search_s=search_s, max_dt=max_dt, points=points, max_frames=max_frames,
                   max_pairs=max_pairs, photometric=photometric, weak=weak)
    report = run_calibrate(collection, params=params, trials=trial or None, store=store, overwrite=overwrite)
    show_calibration(report)


def show_calibration(report) -> None:
    """Render a :class:`ctem.labels.calibrate.CalibrateReport`: the parameters' table, the consistency before and
    after, the unobservable directions, the files written (nothing under ``-q``)."""
    from rich.table import Table

    from ctem.console import console, is_quiet

    if is_quiet():
        return
    first = report.trials[0]
    table = Table(title=f"calibration of {', '.join(first.pooled_with)} (changes about / along the body axes)")
    for col in ("parameter", "prior", "estimate", "standard error", "observable?"):
        table.add_column(col, justify="left" if col == "parameter" else "right", overflow="fold")
    rows = list(first.parameters[:6])
    for t in report.trials:
        rows.append(t.parameters[6])
    rows += first.parameters[7:]
    for p in rows:
        if not p["estimated"]:
            table.add_row(p["name"], f"{p['prior']:.3f} {p['unit']}", "not estimated", "", "")
            continue
        se = "-" if p["stderr"] is None else f"{p['stderr']:.3f}"
        prior = "0 (prior)" if p["unit"] == "deg" else f"{p['prior']:.2f}"
        table.add_row(p["name"], f"{prior} {p['unit']}", f"{p['estimate']:+.3f} {p['unit']}", se,
                      "yes" if p["observable"] else "no")
    console.print(table)
    for t in report.trials:
        console.print(f"trial {t.trial}: consistency {t.consistency_before:.4f} before, {t.consistency_after:.4f} "
                      f"after; {'stored' if t.stored else 'not stored (--store writes it)'}")
    for d in first.unobservable:
        console.print(f"not observable: {d}")
    console.print("wrote " + ", ".join(str(p) for p in report.written))
