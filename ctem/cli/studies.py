"""``ctem studies``: the paper's segmentation studies (Table V, Table IV, Fig. 11) at a stated budget, resumable run
by run, and ``docs/results.md`` rendered from their records (:mod:`ctem.cli.studies_page`); ``--report-only``
renders it again from the kept JSON alone, without running anything."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.cli.seg import hxw, parse_floats, parse_size
from ctem.cli.studies_page import write_page
from ctem.console import console, info, is_quiet
from ctem.errors import CtemError
from ctem.seg.benchmark_plan import RunPlan
from ctem.seg.studies import StudiesParams, StudiesReport, draw_pictures, goals, load_results, run_studies
from ctem.seg.studies.terrain_goals import marsscapes_goals
from ctem.stage import ParamError

P = StudiesParams
_RATIOS = ",".join(f"{r:g}" for r in P.default("ratios"))


def _names(text: str | None) -> tuple[str, ...] | None:
    """``"a,b"`` -> ("a", "b"); None stays None; ``none`` or nothing: ()."""
    if text is None:
        return None
    return tuple(t.strip() for t in text.split(",") if t.strip() and t.strip().lower() != "none")


def _ratios(text: str) -> tuple[float, ...]:
    """Comma-separated shares; ``none`` (or nothing): no Fig. 11."""
    return () if text.strip().lower() in ("", "none") else parse_floats(text, "ratios")


def _seeds(text: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> (0, 1, 2); anything but integers is the option's error (an empty list is the parameters')."""
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ParamError("seeds", f"must be comma-separated integers, got {text!r}") from None


def _command(ctx: typer.Context) -> str:
    """The command line as given (the arguments and the options set on it), recorded in ``studies.json``."""
    words = ["ctem", "studies"]
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name)
        if source is None or source.name != "COMMANDLINE":
            continue
        value = ctx.params[p.name]
        if p.param_type_name == "argument":
            words.append(str(value))
        elif getattr(p, "is_flag", False):
            words.append(p.opts[0] if value else p.secondary_opts[0])
        else:
            words += [p.opts[0], f"{value:g}" if isinstance(value, float) else str(value)]
    return shlex.join(words)


def show_goals(report: StudiesReport) -> None:
    """The goals table of a set of runs (also in the document)."""
    if is_quiet():
        return
    by_name = {r["name"]: r for r in report.records}
    table = Table(title=f"goals ({len(report.ran)} run(s) trained now, {len(report.skipped)} kept from before)")
    for col in ("goal", "target", "measured", "verdict"):
        table.add_column(col)
    judge = marsscapes_goals if report.params.get("goals") == "marsscapes" else goals
    for g in judge([RunPlan.from_json(p) for p in report.plan], by_name, report.dataset["classes"]):
        table.add_row(g["goal"], g["target"], g["measured"], g["verdict"])
    console.print(table)


@app.command("studies")
def studies_cmd(
    ctx: typer.Context,
    dataset: Path | None = typer.Argument(None, help="Dataset folder (build-splits layout); not needed with "
                                                      "--report-only."),
    results: Path = typer.Option(Path("docs/results"), "--results",
                                 help="Folder of the run records (runs/*.json), studies.json and the pictures."),
    doc: Path | None = typer.Option(None, "--doc", help="The Markdown to write (default: RESULTS.md, i.e. "
                                                        "docs/results.md)."),
    work: Path | None = typer.Option(None, "--work", help="Training folders with the checkpoints (default: "
                                                          "~/.cache/ctem/studies/<dataset fingerprint>)."),
    report_only: bool = typer.Option(False, "--report-only", help="Only render the Markdown and draw the pictures "
                                                                  "again from the kept JSON; run nothing."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Run again the runs recorded under another plan "
                                                              "(budget, size, dataset) and replace their records."),
    goals_: str = option(P, "goals"),
    budget_minutes: float | None = option(P, "budget_minutes"),
    headline_share: float = option(P, "headline_share", show_default="1/3"),
    max_epochs: int = option(P, "max_epochs"),
    size: str | None = option(P, "size", default=None),
    crop: str | None = option(P, "crop", default=None, help="HxW. " + P.doc("crop")),
    device: str = option(P, "device"),
    models: str | None = option(P, "models", help="Comma-separated. " + P.doc("models")),
    studies: str = option(P, "studies", default=",".join(P.default("studies")),
                          help="Comma-separated. " + P.doc("studies")),
    ratios: str = option(P, "ratios", default=_RATIOS, help="Comma-separated. " + P.doc("ratios")),
    ratio_images: int = option(P, "ratio_images"),
    batch_size: int = option(P, "batch_size"),
    seeds: str = option(P, "seeds", default=",".join(map(str, P.default("seeds"))),
                        help="Comma-separated. " + P.doc("seeds")),
    peer: str | None = option(P, "peer"),
    no_augment: bool = typer.Option(False, "--no-augment", help="Train without augmentation."),
    class_weight_c: float = option(P, "class_weight_c"),
    init: Path | None = option(P, "init"),
    profile_size: str = option(P, "profile_size", default=hxw(P.default("profile_size"))),
    profile_threads: int = option(P, "profile_threads"),
    fps_warmup: int = option(P, "fps_warmup"),
    fps_repeats: int = option(P, "fps_repeats"),
    overlays: int = option(P, "overlays"),
    workers: int | None = option(P, "workers"),
    threads: int | None = option(P, "threads"),
    in_process_profile: bool = typer.Option(False, "--in-process-profile",
                                            help="Profile in this process (faster, noisier)."),
) -> None:
    """Run the paper's studies (Table V, Table IV, Fig. 11) at a stated budget, resumable run by run; write
    docs/results.md and its pictures."""
    doc = doc if doc is not None else results.with_suffix(".md")
    if report_only:
        loaded = load_results(results)
        write_page(results, doc, loaded, draw_pictures(results, loaded))
        info(f"wrote {doc}")
        return
    if dataset is None:
        raise CtemError("DATASET is needed (or --report-only)")
    params = StudiesParams(
        goals=goals_, budget_minutes=budget_minutes, headline_share=headline_share, max_epochs=max_epochs,
        size=parse_size(size), crop=parse_size(crop, "crop"),
        device=device, models=_names(models) or None, studies=_names(studies), ratios=_ratios(ratios),
        ratio_images=ratio_images, batch_size=batch_size, seeds=_seeds(seeds),
        peer=None if peer is not None and peer.strip().lower() == "none" else (peer or P.default("peer")),
        augment=not no_augment, class_weight_c=class_weight_c, init=None if init is None else str(init),
        profile_size=parse_size(profile_size, "profile_size"), profile_threads=profile_threads,
        fps_warmup=fps_warmup, fps_repeats=fps_repeats, overlays=overlays, workers=workers, threads=threads,
        fresh_process=not in_process_profile)
    report = run_studies(dataset, results, params=params, work=work, command=_command(ctx), overwrite=overwrite)
    write_page(results, doc, load_results(results), report.pictures)
    show_goals(report)
    info(f"wrote {doc}")
