"""The paper's segmentation studies at a stated budget, resumable run by run, and ``docs/results.md`` from them.

One set of runs covers

* **Table V**: every registered model (or ``models``) trained with the same recipe on the train split, batch 8;
* **Table IV**: DABNet's (M, N) grid (:data:`ctem.seg.config.BLOCKS_GRID`); its (2, 2) batch-8 row *is*
  DABNet-Lite's Table V run, the *headline run*, trained once;
* **Fig. 11**: DABNet-Lite trained on a fixed set of train images of which 0-100 % (``ratios``) use their full
  label and the rest their partial mask (:func:`ctem.seg.benchmark.partial_ratio_selection`).

**Budget.** ``budget_minutes`` of training wall time for the whole set (default 180 on CPU): the headline run may
use up to ``headline_share`` of it (a third: 60 of 180 minutes; all of it when ``studies`` leave it alone), the
other runs share the rest equally. A run trains epoch by epoch (``train(..., resume=True)`` with one more epoch
each time) and stops before an epoch that, at its mean pace so far, would end past its limit, or at
``max_epochs``; it always trains at least one epoch (so a run whose single epoch is longer than its limit
overshoots it: the doc shows limit and use side by side).
Validation, evaluation on the test split, profiling and the colour baseline are outside the budget (their time
is recorded too). On CUDA the default is the paper's budget: no time limit, ``max_epochs`` epochs per run at the
images' own size (the paper gives no epoch count: 100, at which the learning rate has decayed to 0.96^100 = 1.7 %
of its start, is ours).

**Store.** Each finished run is one JSON file ``RESULTS/runs/<run>.json`` (schema ``studies_run``: test mIoU,
per-class IoU and recall, confusion, complexity and speed, the colour classifier's scores on the same training
set, the epoch history, the budget, date and commit) and is skipped by a later invocation whose plan gives it
the same ``spec``; a record made under another spec (budget, size, dataset, ...) is replaced only with
``overwrite``. Training folders (checkpoints) live in ``WORK/<run>/`` with a ``progress.json`` (schema
``studies_progress``: epochs and wall time so far): an interrupted run resumes from its last finished epoch. The
invocation itself is ``RESULTS/studies.json`` (schema ``studies``: command, parameters, plan, dataset, date,
commit), from which with the records alone :func:`write_results` regenerates the pictures and the Markdown.

Nothing is printed but progress and one line per run (``ctem.console.info``); the command is
``tools/run_studies.py``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import info
from ctem.errors import CtemError
from ctem.io.atomic import write_bytes
from ctem.io.schema import read_json, write_json
from ctem.seg.benchmark_table import fmt
from ctem.seg.config import BLOCKS_GRID, RATIOS
from ctem.stage import ParamError, Params, Report, not_in_json, param

# --------------------------------------------------------------------------------------------------------------
# the paper's figures (reference paper, Tables IV and V and section V.A.3; NOTES section 6)

#: Table V: model -> (name in the paper, mIoU %, params M, FLOPs G, FPS on a GTX 1080 at 540x960); paper's order
PAPER_TABLE_V: dict[str, tuple[str, float, float, float, float]] = {
    "esnet": ("ESNet", 90.1, 1.66, 24.12, 41.7),
    "espnetv2": ("ESPNetV2", 92.6, 1.25, 5.64, 61.3),
    "fast-scnn": ("Fast-SCNN", 89.5, 1.14, 1.74, 209.6),
    "lednet": ("LEDNet", 91.4, 0.92, 11.37, 45.2),
    "contextnet": ("ContextNet", 90.7, 0.87, 1.75, 186.6),
    "edanet": ("EDANet", 90.5, 0.68, 8.84, 82.1),
    "cgnet": ("CGNet", 92.8, 0.49, 6.90, 55.4),
    "enet": ("ENet", 90.5, 0.36, 3.94, 67.7),
    "dabnet": ("DABNet", 93.2, 0.75, 10.36, 78.9),
    "dabnet-lite": ("DABNet-Lite", 93.0, 0.39, 6.91, 116.1),
}
#: Table IV: (M, N, batch) -> (mIoU %, params M, FLOPs G, FPS)
PAPER_TABLE_IV: dict[tuple[int, int, int], tuple[float, float, float, float]] = {
    (3, 6, 4): (93.2, 0.75, 10.4, 78.9),
    (2, 4, 4): (92.9, 0.56, 8.3, 103.5),
    (2, 2, 4): (92.7, 0.39, 6.9, 116.1),
    (2, 2, 8): (93.0, 0.39, 6.9, 116.1),
}
#: Fig. 11 as the paper's text states it (no values are printed): share of full labels (%) -> the statement
PAPER_FIG11_TEXT: dict[float, str] = {
    0.0: "above 88",
    10.0: "about +4 points over 0 %",
    20.0: "the rise slows down",
    100.0: "about +1 point over 20 %",
}
#: a sketch of Fig. 11 drawn from that text (for the picture only): 88, +4, slowing, +1
PAPER_FIG11_SKETCH: tuple[tuple[float, ...], tuple[float, ...]] = ((0, 10, 20, 100), (88.0, 92.0, 92.5, 93.5))
#: the paper's headline recall statement (Fig. 8)
PAPER_RECALL = 96.0
PAPER_FULL_MIOU = 93.0

# goals of this reproduction (issue 18)
GOAL_MIOU = 0.85
GOAL_CLASS_IOU = 0.60
GOAL_COLOUR_MIOU = 0.40
GOAL_PARTIAL_GAP = 6.0  #: points: partial-only (0 %) within this of 100 % full
GOAL_FLAT_FRACTION = 0.5  #: flattening: the rise 20 -> 100 % at most this share of the rise 0 -> 20 % ...
GOAL_FLAT_POINTS = 1.0  #: ... or at most this many points

HEADLINE = "dabnet-lite"
CPU_SIZE = (135, 240)
CPU_BUDGET_MINUTES = 180.0
TABLES = ("table5", "table4", "fig11")


@dataclass(frozen=True)
class StudiesParams(Params):
    """Parameters of :func:`run_studies`."""

    budget_minutes: float | None = param(None, "Training wall time for the whole set, in minutes; default: 180 on "
                                               "cpu, none on cuda (every run trains max_epochs).", gt=0,
                                         optional=True)
    headline_share: float = param(1 / 3, "Share of the budget DABNet-Lite's headline run may use (the other runs "
                                         "share the rest equally).", gt=0, lt=1)
    max_epochs: int = param(100, "Most epochs of a run (the paper states none; 100 is ours).", ge=1)
    size: tuple[int, int] | None = param(None, "Training size (H, W); default: 135x240 on cpu, the images' own on "
                                               "cuda.", ge=1, optional=True)
    device: str = param("cpu", "cpu or cuda (or cuda:N).")
    models: tuple[str, ...] | None = param(None, "Models of Table V; default: every registered model "
                                                 "(DABNet-Lite always runs: it is the headline run).",
                                           optional=True)
    studies: tuple[str, ...] = param(TABLES, "Studies to run: table5, table4, fig11 (the headline run always runs).",
                                     choices=TABLES)
    ratios: tuple[float, ...] = param(RATIOS, "Fully labelled shares (%) of Fig. 11 (none: skip Fig. 11).", ge=0,
                                      le=100)
    ratio_images: int = param(500, "Training images of Fig. 11.", ge=1)
    batch_size: int = param(8, "Batch size (Table IV: the grid's own).", ge=1)
    seed: int = param(0, "Seed of the training and of Fig. 11's selection.", ge=0)
    augment: bool = param(True, "Scale, flip and brightness augmentation.")
    profile_size: tuple[int, int] = param((540, 960), "Size (H, W) for FLOPs and FPS.", ge=1)
    profile_threads: int = param(2, "CPU threads of the FPS measurement.", ge=1)
    fps_warmup: int = param(3, "Untimed forwards before the timed ones.", ge=0)
    fps_repeats: int = param(10, "Timed forwards per model (median reported).", ge=1)
    overlays: int = param(4, "Test images in the headline run's predictions picture.", ge=0)
    workers: int | None = param(None, "Data-loader worker processes; default: training's own choice, none for "
                                      "evaluation.", ge=0, optional=True, record=False)
    threads: int | None = param(None, "Torch CPU threads for training; default: every core this process may use.",
                                ge=1, optional=True, record=False)
    fresh_process: bool = param(True, "Profile each model in a new Python process (False: in this one).",
                                record=False)

    def cross_check(self) -> None:
        for name in ("size", "profile_size"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, tuple) or len(v) != 2):
                raise ParamError(name, f"must be two numbers (H, W), got {v}")

    @property
    def cuda(self) -> bool:
        return self.device.startswith("cuda")

    def budget_s(self) -> float | None:
        """The whole budget in seconds (None: no time limit)."""
        if self.budget_minutes is not None:
            return 60.0 * float(self.budget_minutes)
        return None if self.cuda else 60.0 * CPU_BUDGET_MINUTES

    def training_size(self, native: tuple[int, int]) -> tuple[int, int]:
        if self.size is not None:
            return (int(self.size[0]), int(self.size[1]))
        return native if self.cuda else CPU_SIZE


def full_budget_hint() -> str:
    """The command and the time that give the figures of ``docs/results.md`` (for the demo to name)."""
    return (f"python tools/run_studies.py DATASET  (--budget-minutes {CPU_BUDGET_MINUTES:g} by default: "
            f"{CPU_BUDGET_MINUTES / 60:g} h of training on the CPU at {CPU_SIZE[0]}x{CPU_SIZE[1]}, plus evaluation "
            f"and profiling; with --device cuda: {StudiesParams.default('max_epochs')} epochs per run at the "
            "images' own size)")


# --------------------------------------------------------------------------------------------------------------
# the plan


@dataclass(frozen=True)
class RunPlan:
    """One run of the set: what it trains, which tables it serves and its time limit."""

    name: str
    model: str
    options: tuple[tuple[str, Any], ...]  #: builder options, sorted items (``modules`` as a tuple)
    batch_size: int
    tables: tuple[str, ...]
    ratio: float | None = None  #: Fig. 11's fully labelled share (%), None: the train split
    headline: bool = False
    time_limit_s: float | None = None

    @property
    def options_dict(self) -> dict[str, Any]:
        return dict(self.options)

    @property
    def modules(self) -> tuple[int, int] | None:
        """DABNet's (M, N) (DABNet-Lite's is (2, 2)), None for other models."""
        if "modules" in self.options_dict:
            return tuple(self.options_dict["modules"])  # type: ignore[return-value]
        return {"dabnet": (3, 6), "dabnet-lite": (2, 2)}.get(self.model)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "model": self.model, "options": _jsonable_options(self.options_dict),
                "batch_size": self.batch_size, "tables": list(self.tables), "ratio": self.ratio,
                "headline": self.headline, "time_limit_s": self.time_limit_s}


def _jsonable_options(options: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()}


def table5_models(params: StudiesParams) -> list[str]:
    """The models of Table V: ``params.models`` or every registered one, DABNet-Lite included, in the paper's
    row order (models the paper lacks last, in registry order)."""
    from ctem.seg.models import check_names, names

    models = list(params.models) if params.models else names()
    check_names(models)
    if HEADLINE not in models:
        models.append(HEADLINE)
    order = list(PAPER_TABLE_V)
    return sorted(dict.fromkeys(models), key=lambda m: (order.index(m) if m in order else len(order),
                                                        models.index(m)))


def plan_runs(params: StudiesParams) -> list[RunPlan]:
    """Every run of the set, headline first, then Table V, Table IV and Fig. 11, with its time limit."""
    from ctem.seg.benchmark import _run_name

    studies = set(params.studies)
    head_tables = ("table5", "table4") if params.batch_size == 8 and "table4" in studies else ("table5",)
    runs: list[dict[str, Any]] = [dict(name=HEADLINE, model=HEADLINE, options=(), batch_size=params.batch_size,
                                       tables=head_tables, headline=True)]
    models = table5_models(params)
    if "table5" in studies:
        for m in models:
            if m != HEADLINE:
                runs.append(dict(name=_run_name(m, {}), model=m, options=(), batch_size=params.batch_size,
                                 tables=("table5",)))
    if "table4" in studies:
        for m, n, b in BLOCKS_GRID:
            if (m, n, b) == (2, 2, params.batch_size):
                continue  # the headline run
            runs.append(dict(name=_run_name("dabnet", {"modules": (m, n)}, b), model="dabnet",
                             options=(("modules", (m, n)),), batch_size=b, tables=("table4",)))
    if "fig11" in studies:
        for r in params.ratios:
            runs.append(dict(name=_run_name(HEADLINE, {}, ratio=float(r)), model=HEADLINE, options=(),
                             batch_size=params.batch_size, tables=("fig11",), ratio=float(r)))
    budget = params.budget_s()
    others = max(1, len(runs) - 1)
    plans = []
    for i, r in enumerate(runs):
        limit = None
        if budget is not None:
            limit = budget * params.headline_share if i == 0 and len(runs) > 1 else \
                budget if i == 0 else budget * (1 - params.headline_share) / others
            limit = round(limit, 3)
        plans.append(RunPlan(time_limit_s=limit, **r))
    return plans


# --------------------------------------------------------------------------------------------------------------
# provenance


def git_commit(start: Path | str | None = None) -> str | None:
    """The commit of HEAD of the repository containing ``start`` (default: ctem's source), read from ``.git``
    (HEAD, the ref's file or ``packed-refs``; a worktree's ``.git`` file is followed); None where there is none."""
    start = Path(start) if start is not None else Path(__file__).resolve().parent
    for folder in (start, *start.parents):
        dot = folder / ".git"
        if dot.is_file():
            text = dot.read_text().strip()
            if text.startswith("gitdir:"):
                gitdir = (folder / text[len("gitdir:"):].strip()).resolve()
                common = gitdir / "commondir"
                base = (gitdir / common.read_text().strip()).resolve() if common.is_file() else gitdir
                return _read_head(gitdir, base)
            return None
        if dot.is_dir():
            return _read_head(dot, dot)
    return None


def _read_head(gitdir: Path, common: Path) -> str | None:
    try:
        head = (gitdir / "HEAD").read_text().strip()
    except OSError:
        return None
    if not head.startswith("ref:"):
        return head if _is_sha(head) else None
    ref = head[len("ref:"):].strip()
    for base in (gitdir, common):
        path = base / ref
        if path.is_file():
            sha = path.read_text().strip()
            return sha if _is_sha(sha) else None
    packed = common / "packed-refs"
    if packed.is_file():
        for line in packed.read_text().splitlines():
            parts = line.split()
            if len(parts) == 2 and parts[1] == ref and _is_sha(parts[0]):
                return parts[0]
    return None


def _is_sha(text: str) -> bool:
    return len(text) in (40, 64) and all(c in "0123456789abcdef" for c in text.lower())


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def dataset_fingerprint(root: Path) -> str:
    """A digest of the dataset's classes.json, splits.json and stats.json: which dataset the runs used."""
    h = hashlib.sha256()
    for name in ("classes.json", "splits.json", "stats.json"):
        p = root / name
        h.update(name.encode())
        h.update(p.read_bytes() if p.is_file() else b"")
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------------------------------------------
# the report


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


def _normalise(obj: Any) -> Any:
    return json.loads(json.dumps(obj))


def record_path(results: Path, name: str) -> Path:
    return results / "runs" / f"{name}.json"


def read_records(results: Path, plans: Sequence[RunPlan]) -> dict[str, dict[str, Any]]:
    """The stored records of ``plans`` that exist (validated)."""
    out = {}
    for p in plans:
        path = record_path(results, p.name)
        if path.is_file():
            out[p.name] = read_json(path, "studies_run")
    return out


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
    """Train one epoch at a time (``train(..., resume=True)`` with one more epoch each call) until the next epoch
    would, at the mean pace so far, end past ``limit_s``, or ``max_epochs`` are done; at least one epoch. Resumes
    from ``run_dir``'s checkpoint when its ``progress.json`` matches ``train_key`` and the checkpoint's epoch."""
    from ctem.seg.train import CHECKPOINT, load_checkpoint, train

    progress = run_dir / "progress.json"
    ckpt = run_dir / CHECKPOINT
    epochs, elapsed = 0, 0.0
    if progress.is_file() and ckpt.is_file():
        prog = read_json(progress, "studies_progress")
        if prog["train_key"] == _normalise(train_key):
            try:
                _, c = load_checkpoint(ckpt)
            except CtemError:
                c = None
            if c is not None and int(c["epoch"]) == prog["epochs"]:
                epochs, elapsed = int(prog["epochs"]), float(prog["elapsed_s"])
                info(f"{run_dir.name}: resuming after epoch {epochs} ({elapsed / 60:.1f} min trained)")
    if epochs == 0 and run_dir.exists():
        progress.unlink(missing_ok=True)
    resumed_from = epochs
    result = None
    stopped_by = "max_epochs"
    while epochs < max_epochs:
        if epochs and limit_s is not None and elapsed + elapsed / epochs > limit_s:
            stopped_by = "time"
            break
        t0 = time.perf_counter()
        result = train(ctx.ds, run_dir, config=replace(tc, epochs=epochs + 1), items=items, resume=epochs > 0,
                       overwrite=True)
        elapsed += time.perf_counter() - t0
        epochs += 1
        write_json(progress, {"version": 1, "name": run_dir.name, "train_key": train_key, "epochs": epochs,
                              "elapsed_s": elapsed}, "studies_progress")
    if result is not None:
        model, history = result.model, result.history
    else:  # nothing left to train: the checkpoint is the run
        model, c = load_checkpoint(ckpt, ctx.params.device)
        history = list(c["history"])
    return {"model": model, "history": history, "elapsed_s": elapsed, "stopped_by": stopped_by,
            "resumed_from": resumed_from}


# --------------------------------------------------------------------------------------------------------------
# goals and extrapolation


@dataclass(frozen=True)
class SaturatingFit:
    """``v(e) = a - b * exp(-(e - 1) / tau)`` fitted to validation mIoU (fractions) against epoch."""

    a: float
    b: float
    tau: float
    points: int
    last_epoch: int

    def value(self, epoch: float) -> float:
        return self.a - self.b * math.exp(-(epoch - 1) / self.tau)

    @property
    def determined(self) -> bool:
        """The asymptote means something: the curve has begun to bend within the epochs seen (tau at most the
        epochs seen) and rises (b > 0)."""
        return self.b > 0 and self.tau <= max(1, self.last_epoch)

    def epochs_to(self, target: float) -> float | None:
        """The epoch at which the fit reaches ``target``; None when the asymptote is below it."""
        if target >= self.a or self.b <= 0:
            return None
        return max(1.0, 1 - self.tau * math.log((self.a - target) / self.b))


def saturating_fit(history: Sequence[dict[str, Any]]) -> SaturatingFit | None:
    """The fit of a run's validation mIoU per epoch (None with fewer than 4 validated epochs or no fit)."""
    pts = [(int(h["epoch"]), float(h["val_miou"])) for h in history if h.get("val_miou") is not None]
    if len(pts) < 4:
        return None
    from scipy.optimize import curve_fit

    x = np.array([e for e, _ in pts], np.float64)
    y = np.array([v for _, v in pts], np.float64)

    def f(e, a, b, tau):
        return a - b * np.exp(-(e - 1) / tau)

    p0 = (min(1.0, y.max() + 0.05), max(1e-3, y.max() - y[0] + 0.05), max(1.0, len(x) / 3))
    try:
        (a, b, tau), _ = curve_fit(f, x, y, p0=p0, bounds=([0.0, -1.0, 0.05], [1.0, 2.0, 1e4]), maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    return SaturatingFit(float(a), float(b), float(tau), len(pts), int(x.max()))


def _pct(v: float | None, digits: int = 1) -> str:
    return fmt(v, 100, digits)


def _min(seconds: float | None) -> str:
    """Minutes, with two decimals under one minute."""
    if seconds is None:
        return "-"
    return f"{seconds / 60:.1f}" if seconds >= 60 else f"{seconds / 60:.2f}"


def goals(records: dict[str, dict[str, Any]], classes: Sequence[str]) -> list[dict[str, str]]:
    """The goals of the reproduction, each ``{"goal", "target", "measured", "verdict", "outlook"}`` (text)."""
    out: list[dict[str, str]] = []
    head = records.get(HEADLINE)
    fit = saturating_fit(head["history"]) if head else None

    def outlook_for(target: float) -> str:
        if head is None:
            return ""
        per_epoch = head["train_seconds"] / max(1, head["epochs"]) / 60
        last_val = next((h["val_miou"] for h in reversed(head["history"]) if h.get("val_miou") is not None), None)
        gap = (f" The test mIoU is {100 * (head['miou'] - last_val):+.1f} points from the last validation mIoU."
               if last_val is not None and head["miou"] is not None else "")
        if fit is None:
            return ("No extrapolation: fewer than 4 validated epochs (or no fit)." + gap).strip()
        if not fit.determined:
            return (f"Extrapolation not determined: over {fit.points} epochs the validation curve has not begun to "
                    f"saturate (fitted time constant {fit.tau:.1f} epochs); more epochs would still raise it." + gap)
        reach = fit.epochs_to(target)
        text = (f"Extrapolation (a fit, not a measurement): validation mIoU(e) = a - b exp(-(e-1)/tau) over "
                f"{fit.points} epochs gives an asymptote a = {100 * fit.a:.1f} % (tau = {fit.tau:.1f} epochs).")
        if reach is None:
            text += f" That is below {100 * target:.0f} %: this recipe at this size does not reach it by more epochs."
        else:
            text += (f" It reaches {100 * target:.0f} % at about epoch {reach:.0f}: about {reach * per_epoch:.0f} "
                     f"min of training in all at the measured {per_epoch:.2f} min per epoch.")
        return text + gap

    if head is None:
        out.append({"goal": "DABNet-Lite test mIoU", "target": ">= 85 %", "measured": "not run",
                    "verdict": "not measured", "outlook": ""})
    else:
        m = head["miou"]
        met = m is not None and m >= GOAL_MIOU
        out.append({"goal": "DABNet-Lite test mIoU", "target": f">= {100 * GOAL_MIOU:.0f} %",
                    "measured": f"{_pct(m)} %", "verdict": _verdict(met, GOAL_MIOU - (m or 0.0)),
                    "outlook": "" if met else outlook_for(GOAL_MIOU)})
        present = [(c, v) for c, v in zip(classes, head["iou"], strict=False) if v is not None]
        worst = min(present, key=lambda cv: cv[1]) if present else None
        below = [f"{c} {_pct(v)} %" for c, v in present if v < GOAL_CLASS_IOU]
        met = worst is not None and worst[1] >= GOAL_CLASS_IOU
        measured = f"lowest {worst[0]} {_pct(worst[1])} %" if worst else "no class in the test split"
        absent = [c for c, v in zip(classes, head["iou"], strict=False) if v is None]
        if absent:
            measured += f" ({', '.join(absent)}: not in the test split)"
        outlook = ""
        if not met and worst is not None:
            outlook = (f"Below the goal: {', '.join(below)}. Per-class IoU is measured once, on the test split after "
                       "the last epoch; the learning curve (validation mIoU, previous line) is the guide to what more "
                       "epochs would give.")
        out.append({"goal": "DABNet-Lite every class IoU", "target": f">= {100 * GOAL_CLASS_IOU:.0f} %",
                    "measured": measured,
                    "verdict": _verdict(met, GOAL_CLASS_IOU - worst[1] if worst else float("nan")),
                    "outlook": outlook})
        c = head["colour"]["miou"]
        met = c is not None and c <= GOAL_COLOUR_MIOU
        out.append({"goal": "colour classifier test mIoU (same training set)",
                    "target": f"<= {100 * GOAL_COLOUR_MIOU:.0f} %", "measured": f"{_pct(c)} %",
                    "verdict": _verdict(met, (c or 0.0) - GOAL_COLOUR_MIOU),
                    "outlook": "" if met else "The colour classifier has no training budget: above the goal, the "
                                              "classes of this dataset are separable by colour alone to that extent."})
    ratio = {r["full_ratio"]: r for r in records.values() if r.get("full_ratio") is not None}
    m = {k: 100 * v["miou"] for k, v in ratio.items() if v["miou"] is not None}
    if 0.0 in m and 100.0 in m:
        gap = m[100.0] - m[0.0]
        met = gap <= GOAL_PARTIAL_GAP
        outlook = ""
        if not met:
            fits = {k: saturating_fit(ratio[k]["history"]) for k in (0.0, 100.0)}
            if all(f is not None and f.determined for f in fits.values()):
                outlook = (f"Extrapolation (fits of validation mIoU per epoch, not measurements): asymptotes "
                           f"{100 * fits[0.0].a:.1f} % (0 % full) and {100 * fits[100.0].a:.1f} % (100 % full), "
                           f"a gap of {100 * (fits[100.0].a - fits[0.0].a):.1f} points.")
            else:
                outlook = ("No extrapolation: the validation curves of the 0 % and 100 % runs are too short to fit "
                           "(at least 4 epochs, and bending) - more epochs per run are needed first.")
        out.append({"goal": "Fig. 11: partial labels only vs 100 % full", "target": f"within {GOAL_PARTIAL_GAP:g} "
                    "points", "measured": f"{m[0.0]:.1f} % vs {m[100.0]:.1f} % ({gap:+.1f} points)",
                    "verdict": _verdict(met, gap - GOAL_PARTIAL_GAP, unit=" points"), "outlook": outlook})
    else:
        out.append({"goal": "Fig. 11: partial labels only vs 100 % full", "target": f"within {GOAL_PARTIAL_GAP:g} "
                    "points", "measured": "the 0 % and 100 % runs are needed", "verdict": "not measured",
                    "outlook": ""})
    if all(k in m for k in (0.0, 20.0, 100.0)):
        before, after = m[20.0] - m[0.0], m[100.0] - m[20.0]
        allowed = max(GOAL_FLAT_POINTS, GOAL_FLAT_FRACTION * before)
        met = after <= allowed
        out.append({"goal": "Fig. 11: flattening after 20 %", "target": f"rise 20 -> 100 % <= max({GOAL_FLAT_POINTS:g}"
                    f" point, {GOAL_FLAT_FRACTION:g} x rise 0 -> 20 %)",
                    "measured": f"rise 0 -> 20 %: {before:+.1f}, 20 -> 100 %: {after:+.1f} points",
                    "verdict": _verdict(met, after - allowed, unit=" points"),
                    "outlook": "" if met else "Each ratio run had a short budget; their curves differ by noise as "
                                              "much as by labels until each has trained for longer."})
    else:
        out.append({"goal": "Fig. 11: flattening after 20 %", "target": "rise 20 -> 100 % small",
                    "measured": "the 0, 20 and 100 % runs are needed", "verdict": "not measured", "outlook": ""})
    return out


def _verdict(met: bool, by: float, unit: str | None = None) -> str:
    if met:
        return "met"
    if not np.isfinite(by):
        return "missed"
    return f"missed by {by:.1f}{unit}" if unit is not None else f"missed by {100 * by:.1f} points"


# --------------------------------------------------------------------------------------------------------------
# pictures and Markdown


def _rel(path: Path, doc: Path) -> str:
    return Path(os.path.relpath(path, doc.parent)).as_posix()


def write_results(results: Path | str, doc: Path | str | None = None) -> str:
    """Regenerate the pictures (those that need no network) and the Markdown from ``results/studies.json`` and
    the run records alone; write ``doc`` (default ``results`` + ``.md``); return its text."""
    from ctem.seg.plots import plot_confusion, plot_learning_curve, plot_ratio_curve, plot_val_curves

    results = Path(results)
    doc = Path(doc) if doc is not None else results.with_suffix(".md")
    meta = read_json(results / "studies.json", "studies")
    plans = [RunPlan(name=p["name"], model=p["model"], options=tuple(sorted(
        (k, tuple(v) if isinstance(v, list) else v) for k, v in p["options"].items())), batch_size=p["batch_size"],
        tables=tuple(p["tables"]), ratio=p["ratio"], headline=p["headline"], time_limit_s=p["time_limit_s"])
        for p in meta["plan"]]
    records = read_records(results, plans)
    classes = meta["dataset"]["classes"]
    pictures: dict[str, str] = {}
    head = records.get(HEADLINE)
    if head is not None:
        fit = saturating_fit(head["history"])
        extra = None
        if fit is not None and fit.determined:
            last = head["epochs"]
            stop = int(max(last * 3, (fit.epochs_to(GOAL_MIOU) or 0) * 1.1, last + 5))
            xs = list(np.linspace(1, stop, 60))
            extra = (xs, [100 * fit.value(x) for x in xs], f"fit a - b exp(-(e-1)/tau): asymptote "
                                                           f"{100 * fit.a:.1f} % (extrapolation)")
        pictures["learning"] = "learning_curve.png"
        plot_learning_curve(head["history"], results / pictures["learning"],
                            f"DABNet-Lite (headline run): {head['epochs']} epoch(s), "
                            f"{head['train_seconds'] / 60:.0f} min", extrapolation=extra,
                            goal=(100 * GOAL_MIOU, f"goal {100 * GOAL_MIOU:.0f} %"))
        pictures["confusion"] = f"confusion_{HEADLINE}.png"
        plot_confusion(np.asarray(head["confusion"]), classes, results / pictures["confusion"],
                       "DABNet-Lite: confusion on the test split (% of each true class)")
    t5 = {p.name: records[p.name] for p in plans if "table5" in p.tables and p.name in records}
    curves = {n: ([h["epoch"] for h in r["history"] if h.get("val_miou") is not None],
                  [100 * h["val_miou"] for h in r["history"] if h.get("val_miou") is not None]) for n, r in t5.items()}
    if any(len(c[0]) for c in curves.values()):
        pictures["table5_curves"] = "table5_val_curves.png"
        plot_val_curves(curves, results / pictures["table5_curves"], "Table V runs: validation mIoU per epoch")
    ratio = sorted((r for r in records.values() if r.get("full_ratio") is not None), key=lambda r: r["full_ratio"])
    ratio = [r for r in ratio if r["miou"] is not None]
    if ratio:
        pictures["ratio"] = "ratio_curve.png"
        n_img = ratio[0]["train_images"]
        plot_ratio_curve({"DABNet-Lite (ours)": ([r["full_ratio"] for r in ratio], [100 * r["miou"] for r in ratio])},
                         results / pictures["ratio"], f"test mIoU vs fully labelled share ({n_img} training images)",
                         reference={"paper (sketch from its text: >88, +4, flat after 20 %)": PAPER_FIG11_SKETCH})
    text = results_markdown(meta, plans, records, {k: _rel(results / v, doc) for k, v in pictures.items()},
                            {n: {k: _rel(results / v, doc) for k, v in r.get("pictures", {}).items()}
                             for n, r in records.items()})
    write_bytes(doc, text.encode())
    return text


def results_markdown(meta: dict[str, Any], plans: Sequence[RunPlan], records: dict[str, dict[str, Any]],
                     pictures: dict[str, str], run_pictures: dict[str, dict[str, str]]) -> str:
    """The text of ``docs/results.md`` (pure: the same inputs give the same text)."""
    classes = meta["dataset"]["classes"]
    devices = sorted({d for r in records.values() for d in r["fps"]}, key=lambda d: (d != "cpu", d))
    done = [p for p in plans if p.name in records]
    L: list[str] = []
    add = L.append
    add("# Results: the paper's segmentation studies at a stated budget")
    add("")
    add("<!-- Generated by tools/run_studies.py from studies.json and runs/*.json of its results folder; do not edit. "
        "Regenerate the text and pictures from the kept JSON alone with: python tools/run_studies.py --report-only "
        "-->")
    add("")
    add(f"Command: `{meta['command'] or 'tools/run_studies.py'}`")
    add("")
    dates = sorted(r["date"] for r in records.values())
    commits = sorted({r["commit"] or "unknown" for r in records.values()})
    add(f"Generated {meta['date']} (UTC) at commit `{meta['commit'] or 'unknown'}`. "
        + (f"{len(done)} of {len(plans)} runs finished, between {dates[0]} and {dates[-1]}, at commit(s) "
           + ", ".join(f"`{c}`" for c in commits) + "." if done else f"None of the {len(plans)} runs has finished."))
    add("")
    ds, mach, prm = meta["dataset"], meta["machine"], meta["params"]
    im = ds["images"]
    add(f"Dataset: `{ds['path']}` (fingerprint `{ds['fingerprint']}`): {im['train']} train / {im['val']} val / "
        f"{im['test']} test images at {ds['native_size'][0]}x{ds['native_size'][1]}, "
        f"{ds['partial_train_images']} train images with both a full label and a partial mask; classes "
        f"{', '.join(classes)}.")
    add("")
    cuda = f" ({mach['cuda_device']})" if mach.get("cuda_device") else ""
    add(f"Machine: {mach['device']}{cuda}, {mach['cpus']} CPU core(s) for this process, torch {mach['torch']}.")
    add("")
    add(_budget_text(meta, plans))
    add("")
    if len(done) < len(plans):
        missing = [p.name for p in plans if p.name not in records]
        add(f"**Not finished yet:** {', '.join(missing)} (their rows say so; run the command again to go on).")
        add("")

    add("## Goals")
    add("")
    add("| goal | target | measured | verdict |")
    add("|---|---|---|---|")
    gl = goals(records, classes)
    for g in gl:
        add(f"| {g['goal']} | {g['target']} | {g['measured']} | {g['verdict']} |")
    add("")
    for g in gl:
        if g["outlook"]:
            add(f"- {g['goal']}: {g['outlook']}")
    if any(g["outlook"] for g in gl):
        add("")

    head = records.get(HEADLINE)
    add("## Headline run: DABNet-Lite (Table V's last row, Table IV's (2, 2) batch-8 row)")
    add("")
    if head is None:
        add("Not run yet.")
    else:
        add(f"{head['epochs']} epoch(s) on {head['train_images']} training images in {_min(head['train_seconds'])} "
            f"min of training ({_limit(head)}; stopped by {head['stopped_by'].replace('_', ' ')}); test mIoU "
            f"**{_pct(head['miou'])} %** (paper: {PAPER_FULL_MIOU} %), pixel accuracy {_pct(head['pixel_accuracy'])} "
            f"%, colour classifier on the same training set {_pct(head['colour']['miou'])} %.")
        add("")
        add("| class | IoU (%) | recall (%) | colour classifier IoU (%) | colour classifier recall (%) |")
        add("|---|---|---|---|---|")
        for i, c in enumerate(classes):
            add(f"| {c} | {_pct(head['iou'][i])} | {_pct(head['recall'][i])} | {_pct(head['colour']['iou'][i])} | "
                f"{_pct(head['colour']['recall'][i])} |")
        add("")
        add(f"The paper (Fig. 8) reports a recall above {PAPER_RECALL:g} % for every terrain class.")
        add("")
        if "learning" in pictures:
            add(f"![DABNet-Lite learning curve]({pictures['learning']})")
            add("")
            add("Training loss and validation mIoU per epoch of the headline run"
                + (", with the saturating fit extended past the last epoch (dashed: an extrapolation, not a "
                   "measurement)." if _fit_shown(head) else "."))
            add("")
        if "confusion" in pictures:
            add(f"![DABNet-Lite confusion matrix]({pictures['confusion']})")
            add("")
        pred = run_pictures.get(HEADLINE, {}).get("predictions")
        if pred:
            add(f"![DABNet-Lite test predictions]({pred})")
            add("")
        add("| epoch | loss | lr | validation mIoU (%) | seconds |")
        add("|---|---|---|---|---|")
        for h in head["history"]:
            add(f"| {h['epoch']} | {h['loss']:.4f} | {h['lr']:.3g} | {_pct(h.get('val_miou'))} | {h['seconds']:.0f} |")
        add("")

    add("## Table V: comparison with the state of the art")
    add("")
    fps_cols = " | ".join(f"FPS ({d})" for d in devices)
    add(f"| Method | mIoU (%) | paper mIoU (%) | Params (M) | paper | FLOPs (G) | paper | {fps_cols} | paper FPS "
        "(GTX 1080) | epochs | train (min) |")
    add("|" + "---|" * (10 + len(devices)))
    for p in plans:
        if "table5" not in p.tables:
            continue
        paper = PAPER_TABLE_V.get(p.model)
        name = paper[0] if paper else p.model
        pm = (f"{paper[1]:.1f}", f"{paper[2]:.2f}", f"{paper[3]:.2f}", f"{paper[4]:.1f}") if paper else ("-",) * 4
        r = records.get(p.name)
        if r is None:
            add(f"| {name} | not run yet | {pm[0]} | - | {pm[1]} | - | {pm[2]} | "
                + " | ".join("-" for _ in devices) + f" | {pm[3]} | - | - |")
            continue
        fps = " | ".join(fmt(r["fps"].get(d)) for d in devices)
        add(f"| {name} | {_pct(r['miou'])} | {pm[0]} | {r['params'] / 1e6:.2f} | {pm[1]} | {r['gmac']:.2f} | {pm[2]} "
            f"| {fps} | {pm[3]} | {r['epochs']} | {_min(r['train_seconds'])} |")
    add("")
    add(_conventions(meta))
    add("")
    if "table5_curves" in pictures:
        add(f"![Table V validation curves]({pictures['table5_curves']})")
        add("")

    add("## Table IV: DABNet with different DAB module counts")
    add("")
    add(f"| M | N | Batch-size | mIoU (%) | paper mIoU (%) | Params (M) | paper | FLOPs (G) | paper | {fps_cols} | "
        "paper FPS (GTX 1080) | epochs | run |")
    add("|" + "---|" * (12 + len(devices)))
    for m, n, b in BLOCKS_GRID:
        paper4 = PAPER_TABLE_IV[(m, n, b)]
        p = next((q for q in plans if "table4" in q.tables and q.modules == (m, n) and q.batch_size == b), None)
        r = records.get(p.name) if p is not None else None
        pm = f"{paper4[0]:.1f}"
        if r is None:
            add(f"| {m} | {n} | {b} | {'not run yet' if p else 'not planned'} | {pm} | - | {paper4[1]:.2f} | - | "
                f"{paper4[2]:.1f} | " + " | ".join("-" for _ in devices) + f" | {paper4[3]:.1f} | - | "
                f"{p.name if p else '-'} |")
            continue
        fps = " | ".join(fmt(r["fps"].get(d)) for d in devices)
        add(f"| {m} | {n} | {b} | {_pct(r['miou'])} | {pm} | {r['params'] / 1e6:.2f} | {paper4[1]:.2f} | "
            f"{r['gmac']:.2f} | {paper4[2]:.1f} | {fps} | {paper4[3]:.1f} | {r['epochs']} | {p.name} |")
    add("")

    add("## Fig. 11: full vs partial annotation")
    add("")
    ratio_plans = [p for p in plans if p.ratio is not None]
    if not ratio_plans:
        add("Not planned (no ratios, or fig11 left out of the studies).")
    else:
        add("| Full (%) | Full imgs | Partial imgs | mIoU (%) | paper (its text) | colour classifier mIoU (%) | epochs "
            "| train (min) |")
        add("|---|---|---|---|---|---|---|---|")
        for p in ratio_plans:
            r = records.get(p.name)
            paper = PAPER_FIG11_TEXT.get(p.ratio, "-")
            if r is None:
                add(f"| {p.ratio:g} | - | - | not run yet | {paper} | - | - | - |")
                continue
            add(f"| {p.ratio:g} | {r['n_full']} | {r['n_partial']} | {_pct(r['miou'])} | {paper} | "
                f"{_pct(r['colour']['miou'])} | {r['epochs']} | {_min(r['train_seconds'])} |")
        add("")
        add("The paper prints no values for Fig. 11; its text says: above 88 % mIoU with partial labels only, about "
            "+4 points at 10 % full, the rise slowing at 20 % and about +1 point more up to 100 %, on 500 training "
            "images. The dashed curve in the picture is a sketch of that text, not the paper's data.")
        add("")
        if "ratio" in pictures:
            add(f"![Fig. 11 ratio curve]({pictures['ratio']})")
            add("")

    add("## Per-class IoU and recall of every run")
    add("")
    add("| run | mIoU (%) | " + " | ".join(f"IoU {c}" for c in classes) + " | "
        + " | ".join(f"recall {c}" for c in classes) + " | colour mIoU (%) |")
    add("|" + "---|" * (3 + 2 * len(classes)))
    for p in done:
        r = records[p.name]
        add(f"| {p.name} | {_pct(r['miou'])} | " + " | ".join(_pct(v) for v in r["iou"]) + " | "
            + " | ".join(_pct(v) for v in r["recall"]) + f" | {_pct(r['colour']['miou'])} |")
    add("")

    add("## Runs and their budget")
    add("")
    add("| run | tables | training images | limit (min) | trained (min) | epochs | stopped by | resumed after epoch | "
        "outside the budget (min) | date | commit |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    earlier = []
    for p in plans:
        r = records.get(p.name)
        lim = _min(p.time_limit_s) if p.time_limit_s is not None else "none"
        tables = ", ".join({"table5": "V", "table4": "IV", "fig11": "Fig. 11"}[t] for t in p.tables)
        if r is None:
            add(f"| {p.name} | {tables} | - | {lim} | not run yet | - | - | - | - | - | - |")
            continue
        if r["time_limit_s"] != p.time_limit_s or r["max_epochs"] != prm["max_epochs"]:
            earlier.append(p.name)
            lim = _min(r["time_limit_s"]) if r["time_limit_s"] is not None else "none"
        extra = sum(r["seconds"].values())
        add(f"| {p.name} | {tables} | {r['train_images']} | {lim} | {_min(r['train_seconds'])} | {r['epochs']} | "
            f"{r['stopped_by'].replace('_', ' ')} | {r['resumed_from_epoch'] or '-'} | {_min(extra)} | {r['date']} | "
            f"`{(r['commit'] or 'unknown')[:12]}` |")
    add("")
    if earlier:
        add(f"**From an earlier plan** (another time limit or epoch cap; their limit is shown): {', '.join(earlier)}. "
            "Run the command again with --overwrite to redo them under this one.")
        add("")
    used = sum(r["train_seconds"] for r in records.values())
    extra = sum(sum(r["seconds"].values()) for r in records.values())
    add(f"Training used {_min(used)} min in all; validation is inside each run's training time; evaluation on the "
        f"test split, profiling and the colour classifier took {_min(extra)} min more. Parameters: "
        + ", ".join(f"{k} {json.dumps(v)}" for k, v in prm.items()) + ".")
    return "\n".join(L) + "\n"


def _fit_shown(head: dict[str, Any]) -> bool:
    fit = saturating_fit(head["history"])
    return fit is not None and fit.determined


def _limit(r: dict[str, Any]) -> str:
    return f"limit {_min(r['time_limit_s'])} min" if r["time_limit_s"] is not None else "no time limit"


def _budget_text(meta: dict[str, Any], plans: Sequence[RunPlan]) -> str:
    prm, ds = meta["params"], meta["dataset"]
    size = f"{ds['training_size'][0]}x{ds['training_size'][1]}"
    head = plans[0]
    if head.time_limit_s is None:
        budget = (f"Budget: no time limit: every run trains {prm['max_epochs']} epochs (the paper's training budget; "
                  "the paper gives no epoch count, 100 is ours)")
    else:
        total = sum(p.time_limit_s or 0.0 for p in plans) / 60
        other = [p.time_limit_s for p in plans[1:]]
        budget = (f"Budget: {total:.4g} min of training wall time for the whole set: the headline run up to "
                  f"{_min(head.time_limit_s)} min, each of the {len(other)} other runs up to "
                  f"{_min(other[0])} min" if other else
                  f"Budget: {total:.4g} min of training wall time: the headline run up to {_min(head.time_limit_s)} "
                  "min")
        budget += (f", at most {prm['max_epochs']} epochs per run. A run stops before an epoch that would end past its "
                   "limit at its mean pace so far (at least one epoch, so a run whose first epoch is longer than its "
                   "limit overshoots it: the runs table shows limit and use)")
    return (budget + f". Training at {size}, batch {prm['batch_size']} (Table IV: its grid's), seed {prm['seed']}, "
            f"augmentation {'on' if prm['augment'] else 'off'}, the paper's recipe otherwise (weighted cross-entropy, "
            "Adam lr 1e-3, weight decay 5e-4, lr x0.96 per epoch); validation mIoU after every epoch; test scores in "
            "the mmsegmentation convention at the labels' own resolution. Times on a shared machine are noisy, and a "
            "time budget makes the epoch counts (so the scores) depend on the machine's speed.")


def _conventions(meta: dict[str, Any]) -> str:
    prm = meta["params"]
    ph, pw = prm["profile_size"]
    return (f"FLOPs (G): ptflops multiply-adds at {ph}x{pw} (the paper's convention). FPS: batch 1 at {ph}x{pw}, "
            f"median of {prm['fps_repeats']} after {prm['fps_warmup']} warm-up, CPU with {prm['profile_threads']} "
            "thread(s) (the paper's FPS are on a GTX 1080). Paper figures: Tables IV and V of the reference paper.")


__all__ = [
    "HEADLINE",
    "PAPER_TABLE_IV",
    "PAPER_TABLE_V",
    "RunPlan",
    "SaturatingFit",
    "StudiesParams",
    "StudiesReport",
    "full_budget_hint",
    "git_commit",
    "goals",
    "plan_runs",
    "read_records",
    "results_markdown",
    "run_studies",
    "saturating_fit",
    "write_results",
]
