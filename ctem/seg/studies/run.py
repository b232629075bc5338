"""Running the studies (:func:`run_studies`): each planned run not yet stored is trained within its time limit
(resumable), evaluated on the test split, profiled and compared with the colour classifier; its record is
stored and the report written."""

from __future__ import annotations

import json
import logging
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem.compute import available_cpus
from ctem.errors import CtemError
from ctem.io.schema import write_json
from ctem.seg.benchmark_plan import RunPlan, jsonable_options
from ctem.seg.benchmark_table import fmt
from ctem.seg.config import RunSettings
from ctem.seg.studies.params import StudiesParams
from ctem.seg.studies.pictures import draw_pictures
from ctem.seg.studies.plan import plan_runs
from ctem.seg.studies.store import dataset_fingerprint, git_commit, normalise, now, read_records, record_path
from ctem.stage import ParamError, Report, not_in_json

log = logging.getLogger(__name__)


@dataclass
class StudiesReport(Report):
    """What :func:`run_studies` did; :meth:`to_json` is ``RESULTS/studies.json``."""

    version: int
    command: str
    date: str  #: when this invocation started (UTC)
    commit: str | None
    params: dict[str, Any]
    dataset: dict[str, Any]  #: path, fingerprint, classes, images per split, native and training size
    machine: dict[str, Any]  #: device, cpu threads, torch version, cuda device name
    plan: list[dict[str, Any]]
    ran: list[str] = field(default_factory=list)  #: runs trained (or finished) by this invocation
    skipped: list[str] = field(default_factory=list)  #: runs already in the store with the same spec
    records: list[dict[str, Any]] = not_in_json(default_factory=list)  #: the planned runs' records, plan order
    results: Path | None = not_in_json(None)
    pictures: dict[str, str] = not_in_json(default_factory=dict)  #: kind -> file in ``results`` (the pictures)


@dataclass(frozen=True)
class _Context:
    """Where and how one invocation works."""

    ds: Any  #: SegDataset
    params: StudiesParams
    size: tuple[int, int]
    results: Path
    work: Path
    fingerprint: str
    commit: str | None
    init_digest: str | None = None  #: of params.init's file: which weights the runs started from


def _spec(ctx: _Context, plan: RunPlan) -> dict[str, Any]:
    """What a finished run must match to be kept: dataset, network, training set, recipe, budget and profile."""
    p = ctx.params
    seed = p.seed if plan.seed is None else plan.seed
    train_set: Any = "train" if plan.ratio is None else {"full_ratio": plan.ratio, "ratio_images": p.ratio_images,
                                                           "selection_seed": seed}
    return {"dataset": ctx.fingerprint, "model": plan.model, "options": jsonable_options(plan.options_dict),
            "batch_size": plan.batch_size, "size": list(ctx.size), "train_set": train_set, "seed": seed,
            "augment": p.augment, "device": p.device, "time_limit_s": plan.time_limit_s,
            "max_epochs": p.max_epochs, "validate": True,
            "profile": {"size": list(p.profile_size), "threads": p.profile_threads, "warmup": p.fps_warmup,
                        "repeats": p.fps_repeats},
            # the class weights' c only where it is not the paper's: the records made before it was a setting hold
            **({"class_weight_c": p.class_weight_c}
               if p.class_weight_c != StudiesParams.default("class_weight_c") else {}),
            **({"crop": list(p.crop)} if p.crop is not None else {}),
            **({"init": ctx.init_digest} if ctx.init_digest else {})}


def _check_init(params: StudiesParams, plans: list[Any]) -> str | None:
    """The digest of ``params.init``'s checkpoint, after checking that every planned run is of its network."""
    if not params.init:
        return None
    # torch-heavy: this module is read by the command line for its parameters alone
    from ctem.seg.checkpoint import CHECKPOINT_FORMAT, read_checkpoint, short_repr
    from ctem.seg.warm_start import file_digest

    cfg = read_checkpoint(params.init, CHECKPOINT_FORMAT)["config"]
    model, options = cfg.get("model"), cfg.get("options") or {}
    other = next((p for p in plans if p.model != model or jsonable_options(p.options_dict) != options), None)
    if other is not None:
        raise ParamError("init", f"{params.init} is a checkpoint of {short_repr(model)} with options "
                                 f"{short_repr(options)}; run "
                                 f"{other.name} is of {other.model!r} with {jsonable_options(other.options_dict)}: "
                                 "start only runs of its network from it (--models and --studies)")
    return file_digest(params.init)


def _train_key(spec: dict[str, Any]) -> dict[str, Any]:
    """The part of a spec that a checkpoint must share to be resumed (the budget and profile do not change the
    epochs already trained)."""
    return {k: v for k, v in spec.items() if k not in ("time_limit_s", "max_epochs", "profile", "device")}


def run_studies(
    dataset_dir: Path | str,
    results: Path | str = "docs/results",
    *,
    params: StudiesParams,
    work: Path | str | None = None,
    command: str = "",
    overwrite: bool = False,
    on_run: Callable[[dict[str, Any], bool], None] | None = None,
) -> StudiesReport:
    """Run every planned run not yet in ``results`` (see the module docstring), then draw the pictures that need
    no network (:func:`ctem.seg.studies.pictures.draw_pictures`). ``work``: training folders (default:
    ``~/.cache/ctem/studies/<dataset fingerprint>``). ``on_run(record, ran)`` is called after each run, ``ran``
    False when it was skipped (already stored). Returns the report (``results/studies.json``); the document
    (``docs/results.md``) is the command line's to render from it (:mod:`ctem.cli.studies_page`)."""
    # torch-heavy: this module is read by the command line for its parameters alone
    from ctem.seg.benchmark_runner import (
        PROFILE_FIELDS,
        Runner,
        partial_ratio_selection,
        profile_devices,
        profile_key,
        selection_items,
    )
    from ctem.seg.data import native_size, open_dataset
    from ctem.seg.profile import resolve_device

    results = Path(results)
    resolve_device(params.device)
    ds = open_dataset(dataset_dir)
    for split in ("train", "test"):
        if not ds.split(split):
            raise CtemError(f"{ds.root}: the {split} split has no samples")
    native = native_size(ds.split("train")[0].image)
    fingerprint = dataset_fingerprint(ds.root)
    work = Path(work) if work is not None else Path.home() / ".cache" / "ctem" / "studies" / fingerprint
    size = params.training_size(native)
    plans = plan_runs(params)
    ctx = _Context(ds, params, size, results, work, fingerprint, git_commit(), _check_init(params, plans))
    selections: dict[int, Any] = {}  #: by seed: Fig. 11's training sets
    if any(p.ratio is not None for p in plans):
        try:
            for seed in sorted({params.seed if p.seed is None else p.seed for p in plans if p.ratio is not None}):
                selections[seed] = partial_ratio_selection(ds.samples, params.ratio_images, tuple(params.ratios),
                                                           seed)
        except CtemError as e:
            raise CtemError(f"{e}; build the dataset with partial masks (make-partial) or skip Fig. 11 "
                            "(--ratios none or --studies without fig11)") from None

    specs = {p.name: normalise(_spec(ctx, p)) for p in plans}
    stored = read_records(results, plans)
    stale = [n for n, r in stored.items() if r["spec"] != specs[n]]
    if stale and not overwrite:
        raise CtemError(f"{record_path(results, stale[0])}: recorded under another plan (field spec: budget, size, "
                        f"dataset or recipe differ){f' (and {len(stale) - 1} more)' if len(stale) > 1 else ''}; "
                        "pass --overwrite to run it again")

    report = StudiesReport(
        version=1, command=command, date=now(), commit=ctx.commit, params=params.to_json(),
        dataset=_dataset_summary(ds, fingerprint, native, size), machine=_machine(params.device),
        plan=[p.to_json() for p in plans], results=results)
    write_json(results / "studies.json", report.to_json(), "studies")

    runner = Runner(ds, results, RunSettings.of(params), size,
                    profile_devices(params.device), validate=True)
    colours: dict[str, dict[str, Any]] = {}
    for r in stored.values():
        if r["spec"] == specs[r["name"]]:  # what a kept run measured is not measured again
            runner.profiles.setdefault(profile_key(r["model"], r["options"]), {k: r[k] for k in PROFILE_FIELDS})
            colours.setdefault(json.dumps(r["colour_key"]), r["colour"])
    for plan in plans:
        rec = stored.get(plan.name)
        if rec is not None and rec["spec"] == specs[plan.name]:
            report.skipped.append(plan.name)
            if on_run is not None:
                on_run(rec, False)
            continue
        items = None
        selection = None
        if plan.ratio is not None:
            selection = selections[params.seed if plan.seed is None else plan.seed][plan.ratio]
            items = selection_items(selection)
        rec = _run_one(ctx, runner, plan, specs[plan.name], items, selection, colours)
        write_json(record_path(results, plan.name), rec, "studies_run")
        report.ran.append(plan.name)
        if on_run is not None:
            on_run(rec, True)
    write_json(results / "studies.json", report.to_json(), "studies")
    report.records = [r for r in (read_records(results, plans).get(p.name) for p in plans) if r is not None]
    report.pictures = draw_pictures(results)
    return report


def _dataset_summary(ds: Any, fingerprint: str, native: tuple[int, int], size: tuple[int, int]) -> dict[str, Any]:
    return {"path": str(ds.root), "fingerprint": fingerprint, "classes": ds.classes.names,
            "images": {s: len(ds.split(s)) for s in ("train", "val", "test")},
            "partial_train_images": sum(1 for s in ds.split("train") if s.full_annotation and s.partial_annotation),
            "native_size": list(native), "training_size": list(size)}


def _machine(device: str) -> dict[str, Any]:
    import torch  # heavy: see run_studies

    out = {"device": device, "cpus": available_cpus(), "torch": torch.__version__, "platform": platform.machine(),
           "cuda_device": None}
    if device.startswith("cuda") and torch.cuda.is_available():
        out["cuda_device"] = torch.cuda.get_device_name(torch.device(device))
    return out


def _run_one(ctx: _Context, runner: Any, plan: RunPlan, spec: dict[str, Any], items: list | None,
             selection: list | None, colours: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Train (within the run's limit, resumable), evaluate, profile and score the colour baseline of one run (the
    shared :class:`ctem.seg.benchmark_runner.Runner`): its record."""
    import torch  # torch-heavy, as in run_studies

    from ctem.seg.colour_baseline import colour_baseline  # torch-heavy, as in run_studies
    from ctem.seg.data import training_items
    from ctem.seg.metrics import jsonable

    p, ds = ctx.params, ctx.ds
    limit = f"up to {plan.time_limit_s / 60:.1f} min" if plan.time_limit_s is not None else "no time limit"
    log.info(f"run {plan.name}: {plan.model} {plan.options_dict or ''} batch {plan.batch_size} at "
             f"{ctx.size[0]}x{ctx.size[1]} on {p.device}, {limit}, at most {p.max_epochs} epoch(s)")
    trained = runner.train(plan, ctx.work / plan.name, epochs=p.max_epochs, items=items,
                           time_limit_s=plan.time_limit_s, resume_key=normalise(_train_key(spec)))

    t0 = time.perf_counter()
    cm, sc, kept = runner.evaluate(trained.model, pictures=plan.headline)
    evaluate_s = time.perf_counter() - t0
    pictures = runner.draw(plan.name, kept=kept) if plan.headline and kept else {}
    trained.model = None
    if torch.cuda.is_available():
        torch.cuda.empty_cache()

    t0 = time.perf_counter()
    profile = runner.profile(plan.model, plan.options_dict)
    profile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    train_items = items if items is not None else training_items(ds.split("train"))
    colour_key = normalise({"train_set": spec["train_set"], "size": list(ctx.size), "seed": spec["seed"]})
    ckey = json.dumps(colour_key)
    if ckey not in colours:
        log.info(f"run {plan.name}: colour classifier on the same {len(train_items)} training images")
        colours[ckey] = colour_baseline(train_items, [(s.image, s.annotation) for s in ds.split("test")],
                                        ds.classes, ctx.size, spec["seed"])
    colour_s = time.perf_counter() - t0

    n_full = sum(1 for _, kind in selection if kind == "full") if selection is not None else None
    fin = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
    rec = {
        "version": 1,
        "name": plan.name,
        "model": plan.model,
        "options": jsonable_options(plan.options_dict),
        "batch_size": plan.batch_size,
        "tables": list(plan.tables),
        "headline": plan.headline,
        "seed": spec["seed"],
        "group": plan.group,
        "full_ratio": plan.ratio,
        "n_full": n_full,
        "n_partial": len(selection) - n_full if selection is not None else None,
        "train_images": len(train_items),
        "spec": spec,
        "time_limit_s": plan.time_limit_s,
        "max_epochs": p.max_epochs,
        "epochs": len(trained.history),
        "stopped_by": "time" if trained.stopped_by == "time" else "max_epochs",
        "resumed_from_epoch": trained.resumed_from,
        "train_seconds": trained.elapsed_s,
        "seconds": {"evaluate": evaluate_s, "profile": profile_s, "colour": colour_s},
        "miou": fin(sc["miou"]),
        "pixel_accuracy": fin(sc["pixel_accuracy"]),
        "mean_accuracy": fin(sc["mean_accuracy"]),
        "iou": jsonable(sc["iou"]),
        "recall": jsonable(sc["recall"]),
        "confusion": cm.tolist(),
        **profile,
        "colour_key": colour_key,
        "colour": colours[ckey],
        "history": trained.history,
        "pictures": pictures,
        "date": now(),
        "commit": ctx.commit,
        "checkpoint": str(ctx.work / plan.name / "checkpoint.pt"),
    }
    log.info(f"run {plan.name}: {rec['epochs']} epoch(s) in {rec['train_seconds'] / 60:.1f} min (stopped by "
             f"{rec['stopped_by'].replace('_', ' ')}), test mIoU {fmt(rec['miou'], 100)} %, colour classifier "
             f"{fmt(rec['colour']['miou'], 100)} %")
    return rec
