"""``ctem build-splits`` and ``ctem validate``: a dataset split by trial, and its checks."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from ctem.cli.app import app
from ctem.cli.options import option
from ctem.console import console, info, is_quiet, labelled
from ctem.errors import CtemError
from ctem.splits.assign import SPLITS
from ctem.splits.build import SplitParams, SplitsReport
from ctem.stage import ParamError


def _ids(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def parse_ratios(text: str) -> tuple[float, ...]:
    """``"0.7,0.13,0.17"`` -> (0.7, 0.13, 0.17); a clear error on anything else (range and sum are
    :class:`SplitParams`' checks)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ParamError("ratios", f"must be three numbers (train,val,test) such as 0.7,0.13,0.17, "
                                   f"got {text!r}") from None
    if len(values) != 3:
        raise ParamError("ratios", f"must be three numbers (train,val,test), got {len(values)}: {text!r}")
    return values


def show_splits_report(report: SplitsReport) -> None:
    """The summary of a build: per split trials, images, share and target, the class proportions, the image-only
    trials and the frames dropped."""
    if is_quiet():
        return
    ratios, label_source = report.parameters["ratios"], report.parameters["label_source"]
    table = Table(title=f"dataset {report.out}")
    for col in ("split", "trials", "images", "share", "target", "labelled px"):
        table.add_column(col, justify="left" if col == "split" else "right")
    props = Table(title="class proportions p_k (share of labelled pixels)")
    props.add_column("split")
    for name in report.stats["classes"]:
        props.add_column(name, justify="right")
    for i, s in enumerate(SPLITS):
        st = report.stats["splits"][s]
        table.add_row(s, str(len(report.trials[s])), str(st["images"]), f"{report.achieved[s]:.3f}",
                      "-" if report.assignment.method == "fixed" else f"{ratios[i]:.3f}", f"{st['labelled_pixels']:,}")
        props.add_row(s, *(f"{p:.3f}" for p in st["class_proportions"]))
    console.print(table)
    console.print(props)
    dropped = {k: sum(r[k] for r in report.trial_rows) for k in ("dropped_still", "dropped_similar",
                                                                   "dropped_cross_trial")}
    image_rows = [r for r in report.trial_rows if r["source"] == "images"]
    if image_rows:
        fallback = [r["trial"] for r in image_rows if r["label_source"] != label_source]
        line = (f"{len(image_rows)} image-only trial(s) ({', '.join(r['trial'] for r in image_rows)}): no poses, "
                "thinned by image similarity only")
        if fallback:
            line += (f"; full labels of {', '.join(fallback)} from annotations/ (they have no {label_source}/ "
                     f"for --label-source {label_source})")
        console.print(line, soft_wrap=True)
    a = report.assignment
    how = ("assignment fixed (--val-trials and --test-trials)" if a.method == "fixed" else
           f"assignment by {a.method}, ratio error {a.ratio_error:.3f} (best {a.best_ratio_error:.3f})")
    console.print(
        f"frames dropped: {dropped['dropped_still']} still, {dropped['dropped_similar']} similar, "
        f"{dropped['dropped_cross_trial']} near-duplicates of other trials; {how}, class distance "
        f"{a.class_distance:.3f}; "
        f"chart {report.chart}", soft_wrap=True)


@app.command("build-splits")
def build_splits_cmd(
    collection: Path = typer.Argument(..., help="Collection folder (classes.json, trials/)."),
    out: Path = typer.Argument(..., help="Dataset folder to create."),
    ratios: str = option(SplitParams, "ratios", default=",".join(f"{r:g}" for r in SplitParams.default("ratios"))),
    min_translation: float = option(SplitParams, "min_translation"),
    min_rotation: float = option(SplitParams, "min_rotation"),
    max_similarity: float = option(SplitParams, "max_similarity"),
    partial_trials: str = option(SplitParams, "partial_trials", default="",
                                 help="Comma-separated trials trained on their partial/ masks (train only)."),
    val_trials: str = option(SplitParams, "val_trials", default="",
                             help="Comma-separated trials fixed to val (with --test-trials too, every other trial "
                                  "goes to train: a chosen fold)."),
    test_trials: str = option(SplitParams, "test_trials", default="",
                              help="Comma-separated trials fixed to test (with --val-trials too, every other "
                                   "trial goes to train)."),
    label_source: str = option(SplitParams, "label_source"),
    seed: int = option(SplitParams, "seed", "-s"),
    pack: str = option(SplitParams, "pack", default="",
                       help="Also write HDF5 packs of these splits (comma-separated, or all)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
) -> None:
    """Thin frames, split whole trials into train/val/test and write an mmsegmentation-style dataset."""
    from ctem.splits.build import build_splits

    params = SplitParams(ratios=parse_ratios(ratios), min_translation=min_translation, min_rotation=min_rotation,
                         max_similarity=max_similarity, partial_trials=tuple(_ids(partial_trials)),
                         val_trials=tuple(_ids(val_trials)), test_trials=tuple(_ids(test_trials)),
                         label_source=label_source, seed=seed, pack=tuple(_ids(pack)))
    report = build_splits(collection, out, params=params, overwrite=overwrite)
    if not is_quiet():
        show_splits_report(report)


@app.command("validate")
def validate_cmd(dataset: Path = typer.Argument(..., help="Dataset folder written by ctem build-splits.")) -> None:
    """Check a dataset: schemas, files, sizes, label values, trials in one split, no near-duplicates across
    splits, partial samples in train only. Exit 0 when valid, else list the problems and exit 1."""
    from ctem.splits.validate import validate_dataset

    problems = validate_dataset(dataset)
    if problems:
        for p in problems:
            console.print(labelled("problem:", "red", p), soft_wrap=True)
        raise CtemError(f"{dataset}: {len(problems)} problem(s) found")
    info(f"{dataset}: valid")
