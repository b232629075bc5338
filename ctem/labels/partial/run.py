"""Partial labels of a collection: per trial, every frame of the source folder cut into a partial label, the
frames and ``partial.json`` written together (built aside, then renamed), and the reports."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ctem.errors import CtemError
from ctem.interrupts import deferred
from ctem.io.atomic import check_overwrite, os_error_message, swap_entries
from ctem.io.classes import ClassMap
from ctem.io.labels import read_label, write_label
from ctem.io.layout import Collection, Trial, frame_name
from ctem.io.schema import dumps, read_json, validate
from ctem.io.trial_lock import reading_trials
from ctem.labels.partial.definitive import largest_margin
from ctem.labels.partial.mask import frame_rng, make_partial_mask
from ctem.labels.partial.params import PartialParams
from ctem.labels.shapes import KINDS
from ctem.parallel import Task, run_tasks
from ctem.stage import Report, not_in_json

log = logging.getLogger(__name__)

SCHEMA = "partial"
REPORT_NAME = "partial.json"
CONFIDENT_SOURCE = "labels"
"""The one label source with a confidence folder (propagated labels)."""
WARN_FRAMES = 5
"""Console warnings about empty frames per trial before they are summarised."""
OUTPUTS = ("partial", REPORT_NAME)
"""A trial's outputs, swapped in together."""
BUILD_TAG = "partial"
"""The build folder inside the trial: ``.partial.tmp-PID-RANDOM``."""


# --- statistics -----------------------------------------------------------------------------------------------
def _dist(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray(values, np.float64)
    p10, med, p90 = np.percentile(v, [10, 50, 90])
    return {
        "mean": round(float(v.mean()), 4),
        "min": round(float(v.min()), 4),
        "p10": round(float(p10), 4),
        "median": round(float(med), 4),
        "p90": round(float(p90), 4),
        "max": round(float(v.max()), 4),
    }


def shape_statistics(frames: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per shape kind (e.g. ``polygon-concave``): type, count and the distributions (mean, min, p10, median,
    p90, max) of area (pixels), solidity and eccentricity of the shapes as drawn (after clipping)."""
    by_kind: dict[str, list[dict[str, Any]]] = {}
    for fr in frames:
        for s in fr["shapes"]:
            by_kind.setdefault(s["kind"], []).append(s)
    out: dict[str, Any] = {}
    for shape_type, kinds in KINDS.items():
        for kind in kinds:
            items = by_kind.get(kind)
            if not items:
                continue
            out[kind] = {
                "type": shape_type,
                "count": len(items),
                "area": _dist([s["area"] for s in items]),
                "solidity": _dist([s["solidity"] for s in items]),
                "eccentricity": _dist([s["eccentricity"] for s in items]),
            }
    return out


def summarise(frames: Sequence[dict[str, Any]], classes: ClassMap) -> dict[str, Any]:
    """The ``summary`` of a trial's report from its frames' entries."""
    cov = [f["coverage"] for f in frames]
    pixels: dict[str, int] = {}
    frames_with: dict[str, int] = {}
    for f in frames:
        for c, n in f["classes"].items():
            pixels[c] = pixels.get(c, 0) + n
            frames_with[c] = frames_with.get(c, 0) + 1
    order = [str(c) for c in classes.ids]
    return {
        "frames": len(frames),
        "frames_without_definitive_area": sum(1 for f in frames if f["definitive_fraction"] == 0),
        "frames_below_coverage": sum(1 for f in frames if f["below_coverage"]),
        "coverage": {
            "mean": round(float(np.mean(cov)), 6),
            "min": round(float(np.min(cov)), 6),
            "max": round(float(np.max(cov)), 6),
        },
        "shapes": sum(len(f["shapes"]) for f in frames),
        "class_pixels": {c: pixels[c] for c in order if c in pixels},
        "class_frames": {c: frames_with[c] for c in order if c in frames_with},
    }


# --- reports --------------------------------------------------------------------------------------------------
@dataclass
class TrialPartialReport(Report):
    """What ``trials/<t>/partial.json`` holds (schema ``partial``), and where the partial labels went."""

    version: int
    trial: str
    source: str
    ignore_index: int
    params: dict[str, Any]
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)
    shape_stats: dict[str, Any] = dataclasses.field(default_factory=dict)
    frames: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    path: str = not_in_json("")


@dataclass
class PartialReport(Report):
    """The label source, the trials written (in order) and the trials skipped for lack of the source."""

    source: str
    trials: list[TrialPartialReport]
    skipped: list[str]


def read_report(trial: Trial) -> dict[str, Any]:
    """A trial's ``partial.json``, validated."""
    return read_json(trial.dir / REPORT_NAME, SCHEMA)


# --- a collection -------------------------------------------------------------------------------------------------
def _read_frame(trial: Trial, source: str, frame: int, classes: ClassMap) -> tuple[np.ndarray, np.ndarray | None]:
    label = read_label(trial.frame_path(source, frame), classes=classes)
    confidence = None
    if source == CONFIDENT_SOURCE:
        confidence = read_label(trial.frame_path("confidence", frame), shape=label.shape)
    return label, confidence


def trial_problem(trial: Trial, source: str) -> str | None:
    """Why ``trial`` cannot be processed from ``source`` (None if it can)."""
    folder = trial.folder(source)
    if not folder.is_dir():
        return f"trial {trial.id}: no {source}/ folder ({folder})"
    frames = trial.frames_in(source)
    if not frames:
        return f"trial {trial.id}: no label PNGs in {folder}"
    if source == CONFIDENT_SOURCE:
        conf = trial.folder("confidence")
        if not conf.is_dir():
            return f"trial {trial.id}: propagated labels without a confidence/ folder ({conf})"
        missing = [frame_name(i) for i in frames if not trial.frame_path("confidence", i).is_file()]
        if missing:
            return (f"trial {trial.id}: {len(missing)} frame(s) of labels/ have no confidence PNG, "
                    f"e.g. {conf / missing[0]}.png")
    return None


def _report_params(params: PartialParams) -> dict[str, Any]:
    return {
        "coverage": list(params.coverage),
        "margin": int(params.margin),
        "min_margin": int(params.min_margin),
        "shapes": list(params.shapes),
        "per_class": bool(params.per_class),
        "seed": int(params.seed),
        "confidence_threshold": params.confidence_threshold if params.source == CONFIDENT_SOURCE else None,
    }


def _write_trial(trial: Trial, classes: ClassMap, params: PartialParams, build: str,
                 ) -> tuple[TrialPartialReport | None, list[str], str | None]:
    """A task (in this process or on a Dask worker): cut every frame of ``params.source`` of ``trial`` into a
    partial label, written with ``partial.json`` into the caller's build folder ``build`` (``partial/<frame>.png``,
    ``partial.json``). Returns (the report or None, the warnings to show, why the trial produced nothing or
    None): a trial that cannot be produced is not an error of the run (the others are still written)."""
    source = params.source
    build_dir = Path(build)
    frames = trial.frames_in(source)
    json_path = trial.dir / REPORT_NAME
    records: list[dict[str, Any]] = []
    warnings: list[str] = []
    warned = 0
    # a retry (Dask reschedules the task of a worker that died) starts afresh: the dead attempt's files go
    shutil.rmtree(build_dir / "partial", ignore_errors=True)
    (build_dir / REPORT_NAME).unlink(missing_ok=True)
    try:
        for i in frames:
            label, confidence = _read_frame(trial, source, i, classes)
            mask, rep = make_partial_mask(label, confidence, classes, frame_rng(params.seed, trial.id, i), params)
            if "warning" in rep:
                warned += 1
                if warned <= WARN_FRAMES:
                    warnings.append(f"trial {trial.id} frame {frame_name(i)}: {rep['warning']}")
            if not build_dir.is_dir():  # the run failed elsewhere and removed its build folder: write nothing more
                raise CtemError(f"{build_dir}: the build folder is gone (the run was stopped)")
            write_label(build_dir / "partial" / f"{frame_name(i)}.png", mask)
            records.append({"frame": i, **rep})
        if warned == len(frames):
            sizes = []
            for i in frames:
                label, confidence = _read_frame(trial, source, i, classes)
                sizes.append(largest_margin(label, classes, confidence, params.confidence_threshold))
            raise CtemError(
                f"trial {trial.id}: no definitive area in any of its {len(frames)} frames of {source}/ at "
                f"margin {params.smallest_margin}"
                + (f" and confidence_threshold {params.confidence_threshold}" if source == CONFIDENT_SOURCE else "")
                + f" (the largest margin any frame allows is {max(sizes)} px); nothing written for this trial"
            )
        if warned > WARN_FRAMES:
            warnings.append(f"trial {trial.id}: {warned} of {len(frames)} frames have no definitive area (empty "
                            f"partial labels)")
        report = TrialPartialReport(1, trial.id, source, classes.ignore_index, _report_params(params),
                                    summarise(records, classes), shape_statistics(records), records,
                                    str(trial.folder("partial")))
        obj = json.loads(dumps(report.to_json()))
        validate(obj, SCHEMA, str(json_path))
        (build_dir / REPORT_NAME).write_text(dumps(obj))
    except CtemError as e:
        msg = str(e)
        return None, warnings, msg if msg.startswith(f"trial {trial.id}") else f"trial {trial.id}: {msg}"
    except OSError as e:
        return None, warnings, f"trial {trial.id}: {os_error_message(e, trial.folder('partial'))}"
    return report, warnings, None


def _abort(stack: contextlib.ExitStack, reason: str) -> None:
    """Leave a trial's :func:`swap_entries` as on an error: its build folder removed, its outputs as they were."""
    try:
        raise CtemError(reason)
    except CtemError as e:
        stack.__exit__(type(e), e, e.__traceback__)


def _frame_span(trial: Trial, source: str) -> str:
    frames = trial.frames_in(source)
    return f"{frames[0]}-{frames[-1]}" if frames else "none"


def make_partial_collection(
    root: Path | str,
    *,
    params: PartialParams | None = None,
    trials: Sequence[str] | None = None,
    overwrite: bool = False,
) -> PartialReport:
    """Write ``trials/<t>/partial/<frame>.png`` and ``trials/<t>/partial.json`` for every frame of the
    ``params.source`` folder (``labels`` with ``confidence``, ``ground_truth`` or ``annotations``) of the named
    trials (all when None); ``params`` default to :class:`PartialParams`. Each trial's outputs appear at once
    (built aside, then renamed).

    With ``trials`` None, trials without the source folder are skipped with a warning; a named trial
    without it is an error. Trials that cannot be produced (missing folders, label values outside the class
    map, no definitive area in any frame) are reported together in one CtemError after the others are
    written.
    """
    params = params or PartialParams()
    source = params.source
    coll = Collection.open(root)
    classes = coll.classes
    selected = coll.trials(list(dict.fromkeys(trials)) if trials else None)  # each named trial once
    with reading_trials((t.dir for t in selected), "make-partial"):
        failures: list[str] = []
        todo: list[Trial] = []
        skipped: list[str] = []
        for t in selected:
            problem = trial_problem(t, source)
            if problem is None:
                todo.append(t)
            elif trials:
                failures.append(problem)
            elif not t.folder(source).is_dir():
                skipped.append(t.id)
            else:
                failures.append(problem)
        if skipped:
            log.warning(f"skipped {len(skipped)} trial(s) without a {source}/ folder: {', '.join(skipped)}")
        if not todo and not failures:
            ids = ", ".join(coll.trial_ids()) or "none"
            raise CtemError(f"{coll.root}: no trial has a {source}/ folder (trials: {ids})")
        for t in todo:  # refuse before doing any work
            check_overwrite(t.folder("partial"), overwrite)
            check_overwrite(t.dir / REPORT_NAME, overwrite)

        done: list[TrialPartialReport] = []
        # one task per trial (in this process or on a Dask cluster), written into a build folder inside the trial;
        # the trials that succeeded are swapped in once every task has finished, the others are left as they were
        stacks: list[contextlib.ExitStack] = []
        try:
            builds = []
            with deferred():  # a signal between a build folder's mkdir and its stack's listing would leave it behind
                for t in todo:
                    stack = contextlib.ExitStack()
                    stacks.append(stack)
                    builds.append(stack.enter_context(swap_entries(t.dir, OUTPUTS, overwrite, BUILD_TAG)))
            tasks = [Task(f"trial {t.id}, frames {_frame_span(t, source)}", (t, classes, params, str(b)),
                          weight=max(1, len(t.frames_in(source)))) for t, b in zip(todo, builds, strict=True)]
            results = list(run_tasks(_write_trial, tasks, cluster=params.cluster, description="partial labels",
                                     shared=builds))
        except BaseException:
            for stack in stacks:
                _abort(stack, "stopped")
            raise
        for t, stack, (rep, warnings, failure) in zip(todo, stacks, results, strict=True):
            for w in warnings:
                log.warning(w)
            if failure is not None:
                failures.append(failure)
                _abort(stack, failure)
                continue
            try:
                stack.close()  # swap the trial's outputs in
            except CtemError as e:
                failures.append(str(e) if str(e).startswith(f"trial {t.id}") else f"trial {t.id}: {e}")
                continue
            s = rep.summary
            log.info(f"trial {t.id}: {s['frames']} partial labels, mean coverage {100 * s['coverage']['mean']:.1f} %, "
                     f"{s['shapes']} shapes -> {t.folder('partial')}")
            done.append(rep)
        if failures:
            head = f"{len(failures)} of {len(selected)} trial(s) produced nothing" + (
                f" ({len(done)} written)" if done else ""
            )
            raise CtemError(f"{head}: " + "; ".join(failures))
        return PartialReport(source, done, skipped)


__all__ = ["REPORT_NAME", "SCHEMA", "PartialReport", "TrialPartialReport", "make_partial_collection",
           "read_report", "shape_statistics", "summarise", "trial_problem"]
