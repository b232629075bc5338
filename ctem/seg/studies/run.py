"""Running the studies (:func:`run_studies`): each planned run not yet stored is trained within its time limit
(resumable), evaluated on the test split, profiled and compared with the colour classifier; its record is
stored and the report written."""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import info
from ctem.errors import CtemError
from ctem.io.schema import read_json, write_json
from ctem.seg.benchmark_table import fmt
from ctem.seg.studies.page import write_results
from ctem.seg.studies.params import StudiesParams
from ctem.seg.studies.plan import RunPlan, _jsonable_options, plan_runs
from ctem.seg.studies.store import _normalise, _now, dataset_fingerprint, git_commit, read_records, record_path
from ctem.stage import Report, not_in_json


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
    doc: Path | None = not_in_json(None)
    results: Path | None = not_in_json(None)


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


def _spec(ctx: _Context, plan: RunPlan) -> dict[str, Any]:
    """What a finished run must match to be kept: dataset, network, training set, recipe, budget and profile."""
    p = ctx.params
    train_set: Any = "train" if plan.ratio is None else {"full_ratio": plan.ratio, "ratio_images": p.ratio_images,
                                                           "selection_seed": p.seed}
    return {"dataset": ctx.fingerprint, "model": plan.model, "options": _jsonable_options(plan.options_dict),
            "batch_size": plan.batch_size, "size": list(ctx.size), "train_set": train_set, "seed": p.seed,
            "augment": p.augment, "device": p.device, "time_limit_s": plan.time_limit_s,
            "max_epochs": p.max_epochs, "validate": True,
            "profile": {"size": list(p.profile_size), "threads": p.profile_threads, "warmup": p.fps_warmup,
                        "repeats": p.fps_repeats}}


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
    doc: Path | str | None = None,
    command: str = "",
    overwrite: bool = False,
    on_run: Callable[[dict[str, Any], bool], None] | None = None,
) -> StudiesReport:
    """Run every planned run not yet in ``results`` (see the module docstring), then write the pictures and
    ``doc`` (default: ``results`` + ``.md``, e.g. ``docs/results.md``). ``work``: training folders (default:
    ``~/.cache/ctem/studies/<dataset fingerprint>``). ``on_run(record, ran)`` is called after each run, ``ran``
    False when it was skipped (already stored). Returns the report (``results/studies.json``)."""
    from ctem.seg.data import native_size, open_dataset
    from ctem.seg.profile import resolve_device

    results = Path(results)
    doc = Path(doc) if doc is not None else results.with_suffix(".md")
    resolve_device(params.device)
    ds = open_dataset(dataset_dir)
    for split in ("train", "test"):
        if not ds.split(split):
            raise CtemError(f"{ds.root}: the {split} split has no samples")
    native = native_size(ds.split("train")[0].image)
    fingerprint = dataset_fingerprint(ds.root)
    work = Path(work) if work is not None else Path.home() / ".cache" / "ctem" / "studies" / fingerprint
    size = params.training_size(native)
    ctx = _Context(ds, params, size, results, work, fingerprint, git_commit())
    plans = plan_runs(params)
    selections = None
    if any(p.ratio is not None for p in plans):
        from ctem.seg.benchmark import partial_ratio_selection

        try:
            selections = partial_ratio_selection(ds.samples, params.ratio_images, tuple(params.ratios), params.seed)
        except CtemError as e:
            raise CtemError(f"{e}; build the dataset with partial masks (make-partial) or skip Fig. 11 "
                            "(--ratios none or --studies without fig11)") from None

    specs = {p.name: _normalise(_spec(ctx, p)) for p in plans}
    stored = read_records(results, plans)
    stale = [n for n, r in stored.items() if r["spec"] != specs[n]]
    if stale and not overwrite:
        raise CtemError(f"{record_path(results, stale[0])}: recorded under another plan (field spec: budget, size, "
                        f"dataset or recipe differ){f' (and {len(stale) - 1} more)' if len(stale) > 1 else ''}; "
                        "pass --overwrite to run it again")

    report = StudiesReport(
        version=1, command=command, date=_now(), commit=ctx.commit, params=params.to_json(),
        dataset=_dataset_summary(ds, fingerprint, native, size), machine=_machine(params.device),
        plan=[p.to_json() for p in plans], results=results, doc=doc)
    write_json(results / "studies.json", report.to_json(), "studies")

    runner = _make_runner(ctx)
    profiles: dict[str, dict[str, Any]] = {}
    colours: dict[str, dict[str, Any]] = {}
    for r in stored.values():
        if r["spec"] == specs[r["name"]]:
            profiles.setdefault(_profile_key(r["model"], r["options"]), _profile_fields(r))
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
            assert selections is not None
            from ctem.seg.benchmark import selection_items

            selection = selections[plan.ratio]
            items = selection_items(selection)
        rec = _run_one(ctx, runner, plan, specs[plan.name], items, selection, profiles, colours)
        write_json(record_path(results, plan.name), rec, "studies_run")
        report.ran.append(plan.name)
        if on_run is not None:
            on_run(rec, True)
    write_json(results / "studies.json", report.to_json(), "studies")
    report.records = [r for r in (read_records(results, plans).get(p.name) for p in plans) if r is not None]
    write_results(results, doc)
    return report


def _dataset_summary(ds: Any, fingerprint: str, native: tuple[int, int], size: tuple[int, int]) -> dict[str, Any]:
    return {"path": str(ds.root), "fingerprint": fingerprint, "classes": ds.classes.names,
            "images": {s: len(ds.split(s)) for s in ("train", "val", "test")},
            "partial_train_images": sum(1 for s in ds.split("train") if s.full_annotation and s.partial_annotation),
            "native_size": list(native), "training_size": list(size)}


def _machine(device: str) -> dict[str, Any]:
    import torch

    from ctem.compute import available_cpus

    out = {"device": device, "cpus": available_cpus(), "torch": torch.__version__, "platform": platform.machine(),
           "cuda_device": None}
    if device.startswith("cuda") and torch.cuda.is_available():
        out["cuda_device"] = torch.cuda.get_device_name(torch.device(device))
    return out


def _make_runner(ctx: _Context) -> Any:
    """A benchmark runner for its test set, overlay choice and profiling (the benchmark's own, reused)."""
    from ctem.seg.benchmark import BenchmarkConfig, _Runner, profile_devices

    p = ctx.params
    config = BenchmarkConfig(
        models=None, study="none", epochs=1, size=ctx.size, device=p.device, batch_size=p.batch_size, seed=p.seed,
        workers=p.workers or 0, threads=p.threads, augment=p.augment, profile_size=p.profile_size,
        profile_threads=p.profile_threads, fps_warmup=p.fps_warmup, fps_repeats=p.fps_repeats, overlays=p.overlays,
        fresh_process=p.fresh_process)
    return _Runner(ctx.ds, ctx.results, config, ctx.size, profile_devices(p.device))


def _profile_key(model: str, options: dict[str, Any]) -> str:
    return json.dumps([model, _jsonable_options(options)], sort_keys=True)


PROFILE_FIELDS = ("params", "gmac", "torch_gflops", "latency_ms", "fps")


def _profile_fields(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: rec[k] for k in PROFILE_FIELDS}


def _run_one(ctx: _Context, runner: Any, plan: RunPlan, spec: dict[str, Any], items: list | None,
             selection: list | None, profiles: dict[str, dict[str, Any]],
             colours: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Train (within the run's limit), evaluate, profile and score the colour baseline of one run: its record."""
    import torch
    from torch.utils.data import DataLoader

    from ctem.seg.colour_baseline import colour_baseline
    from ctem.seg.data import collate_eval, loader_options, training_items
    from ctem.seg.metrics import evaluate, jsonable, scores
    from ctem.seg.profile import resolve_device
    from ctem.seg.train import TrainConfig

    p, ds = ctx.params, ctx.ds
    limit = f"up to {plan.time_limit_s / 60:.1f} min" if plan.time_limit_s is not None else "no time limit"
    info(f"run {plan.name}: {plan.model} {plan.options_dict or ''} batch {plan.batch_size} at "
         f"{ctx.size[0]}x{ctx.size[1]} on {p.device}, {limit}, at most {p.max_epochs} epoch(s)", style="bold")
    tc = TrainConfig(model=plan.model, options=plan.options_dict, epochs=1, batch_size=plan.batch_size,
                     size=ctx.size, augment=p.augment, seed=p.seed, device=p.device, workers=p.workers,
                     threads=p.threads, validate=True)
    trained = _train_within(ctx, ctx.work / plan.name, tc, items, plan.time_limit_s, p.max_epochs,
                            _train_key(spec))
    device = resolve_device(p.device)

    t0 = time.perf_counter()
    loader = DataLoader(runner.test_set, batch_size=4, **loader_options(p.workers or 0), collate_fn=collate_eval)
    keep = runner.overlay_indices() if plan.headline else ()
    cm, kept = evaluate(trained["model"], loader, ds.classes.num_classes, device, ds.classes.ignore_index,
                        keep=keep)
    sc = scores(cm)
    evaluate_s = time.perf_counter() - t0
    pictures: dict[str, str] = {}
    if plan.headline and kept:
        from ctem.seg.plots import plot_predictions

        pictures["predictions"] = f"predictions_{plan.name}.png"
        plot_predictions([runner.test_set.image(k["index"]) for k in kept],
                         [runner.test_set.label(k["index"]) for k in kept], [k["pred"] for k in kept], ds.classes,
                         ctx.results / pictures["predictions"], f"{plan.name}: test predictions")
    del trained["model"]
    if torch.cuda.is_available():
        torch.cuda.empty_cache()

    t0 = time.perf_counter()
    pkey = _profile_key(plan.model, plan.options_dict)
    if pkey not in profiles:
        prof = runner.profile(plan.model, plan.options_dict)
        profiles[pkey] = {"params": prof["params"], "gmac": prof["gmac"], "torch_gflops": prof["torch_gflops"],
                          "latency_ms": {d: v["median_ms"] for d, v in prof["latency"].items()},
                          "fps": {d: v["fps"] for d, v in prof["latency"].items()}}
    profile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    train_items = items if items is not None else training_items(ds.split("train"))
    colour_key = _normalise({"train_set": spec["train_set"], "size": list(ctx.size), "seed": p.seed})
    ckey = json.dumps(colour_key)
    if ckey not in colours:
        info(f"run {plan.name}: colour classifier on the same {len(train_items)} training images")
        colours[ckey] = colour_baseline(train_items, [(s.image, s.annotation) for s in ds.split("test")],
                                        ds.classes, ctx.size, p.seed)
    colour_s = time.perf_counter() - t0

    n_full = sum(1 for _, kind in selection if kind == "full") if selection is not None else None
    fin = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
    rec = {
        "version": 1,
        "name": plan.name,
        "model": plan.model,
        "options": _jsonable_options(plan.options_dict),
        "batch_size": plan.batch_size,
        "tables": list(plan.tables),
        "headline": plan.headline,
        "full_ratio": plan.ratio,
        "n_full": n_full,
        "n_partial": len(selection) - n_full if selection is not None else None,
        "train_images": len(train_items),
        "spec": spec,
        "time_limit_s": plan.time_limit_s,
        "max_epochs": p.max_epochs,
        "epochs": len(trained["history"]),
        "stopped_by": trained["stopped_by"],
        "resumed_from_epoch": trained["resumed_from"],
        "train_seconds": trained["elapsed_s"],
        "seconds": {"evaluate": evaluate_s, "profile": profile_s, "colour": colour_s},
        "miou": fin(sc["miou"]),
        "pixel_accuracy": fin(sc["pixel_accuracy"]),
        "mean_accuracy": fin(sc["mean_accuracy"]),
        "iou": jsonable(sc["iou"]),
        "recall": jsonable(sc["recall"]),
        "confusion": cm.tolist(),
        **profiles[pkey],
        "colour_key": colour_key,
        "colour": colours[ckey],
        "history": trained["history"],
        "pictures": pictures,
        "date": _now(),
        "commit": ctx.commit,
        "checkpoint": str(ctx.work / plan.name / "checkpoint.pt"),
    }
    info(f"run {plan.name}: {rec['epochs']} epoch(s) in {rec['train_seconds'] / 60:.1f} min (stopped by "
         f"{rec['stopped_by'].replace('_', ' ')}), test mIoU {fmt(rec['miou'], 100)} %, colour classifier "
         f"{fmt(rec['colour']['miou'], 100)} %")
    return rec


def _train_within(ctx: _Context, run_dir: Path, tc: Any, items: list | None, limit_s: float | None,
                  max_epochs: int, train_key: dict[str, Any]) -> dict[str, Any]:
    """Train up to ``max_epochs`` in one ``train`` call that stops before an epoch that would, at the mean pace so
    far, end past ``limit_s`` (``TrainConfig.time_limit_s``); at least one epoch. Resumes from ``run_dir``'s
    checkpoint when its ``progress.json`` (written before training starts) matches ``train_key``: an interrupted
    run goes on from its last finished epoch, its earlier epochs' time counted in its limit."""
    from ctem.seg.train import CHECKPOINT, history_seconds, load_checkpoint, train

    progress = run_dir / "progress.json"
    ckpt = run_dir / CHECKPOINT
    resumed_from, elapsed = 0, 0.0
    if progress.is_file() and ckpt.is_file():
        prog = read_json(progress, "studies_progress")
        if prog["train_key"] == _normalise(train_key):
            try:
                _, c = load_checkpoint(ckpt)
            except CtemError:
                c = None
            if c is not None:
                resumed_from, elapsed = int(c["epoch"]), history_seconds(c["history"])
                info(f"{run_dir.name}: resuming after epoch {resumed_from} ({elapsed / 60:.1f} min trained)")
    if resumed_from == 0 and run_dir.exists():  # another run's checkpoint, or none: start afresh
        ckpt.unlink(missing_ok=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(progress, {"version": 1, "name": run_dir.name, "train_key": train_key, "epochs": resumed_from,
                          "elapsed_s": elapsed}, "studies_progress")
    result = train(ctx.ds, run_dir, config=replace(tc, epochs=max_epochs, time_limit_s=limit_s), items=items,
                   resume=resumed_from > 0, overwrite=True)
    elapsed = history_seconds(result.history)
    write_json(progress, {"version": 1, "name": run_dir.name, "train_key": train_key, "epochs": len(result.history),
                          "elapsed_s": elapsed}, "studies_progress")
    return {"model": result.model, "history": result.history, "elapsed_s": elapsed,
            "stopped_by": "time" if result.stopped_by == "time" else "max_epochs", "resumed_from": resumed_from}
