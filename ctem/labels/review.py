"""The review queue (``ctem review-queue``): propagated frames ranked by how much their labels are in doubt.

The doubt of a propagated (non-key) frame comes from what propagation already recorded (``propagation.json``),
so it costs nothing to compute::

    doubt = W_UNLABELLED * unlabelled + W_UNCERTAIN * uncertain + W_CONTESTED * contested
            + W_DISTANCE * distance + W_DISAGREEMENT * disagreement

* ``unlabelled``: share of the frame left without a label (1 - coverage of the whole frame; propagation.json
  files written before issue 28 counted valid-depth pixels only);
* ``uncertain``: mean (1 - confidence) over its labelled pixels;
* ``contested``: share of its valid-depth pixels where the keys voted for different classes;
* ``distance``: frames to the nearest key, over the propagation window (capped at 1);
* ``disagreement``: how much the frame's keys disagree about the ground between them: the largest contested
  share over all the frames labelled by the same keys (0 for a frame with one key).

The queue is the frames by doubt, highest first, with one twist: a frame within ``spacing`` frames of a frame
already queued is put back until every such stretch has had its turn (once one frame near the end of a trial
is corrected and becomes a key, its neighbours gain most of what they would have). ``review.json`` per trial
(schema ``review``) lists every non-key frame in queue order: ``{"frames": [{"frame", "doubt", "rank",
"reasons", "terms", "coverage", "coverage_valid_depth"}]}``: coverage of the whole frame and, beside it, of
its valid-depth pixels (from propagation.json; absent where an older file lacks it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ctem import __version__
from ctem.compute import available_cpus
from ctem.errors import CtemError
from ctem.io.atomic import check_overwrite
from ctem.io.exporters import ExportParams, export_annotation
from ctem.io.importers.annotations import import_annotations
from ctem.io.labels import read_label, write_label
from ctem.io.layout import Collection, Trial
from ctem.io.recording import Recording
from ctem.io.schema import read_json, write_json
from ctem.io.trial_lock import reading_trials
from ctem.labels.propagation import PropagationParams, propagate_collection
from ctem.stage import Params, Report, param

SCHEMA = "review"
REVIEW_NAME = "review.json"

W_UNLABELLED = 1.0
"""An unlabelled pixel is a sure deficit: the unlabelled share counts in full."""
W_UNCERTAIN = 0.5
"""Low confidence is a likely, not a sure, error: mean (1 - confidence) counts half."""
W_CONTESTED = 1.0
"""Where keys voted for different classes at least one of them is wrong there: the contested share counts in
full."""
W_DISTANCE = 0.05
"""Farther from a key, more drift and more unseen ground; a small weight that mostly breaks ties."""
W_DISAGREEMENT = 0.5
"""Keys that disagree about the ground between them make every frame they label doubtful, not only the
contested pixels of one frame: half weight."""
WEIGHTS = {"unlabelled": W_UNLABELLED, "uncertain": W_UNCERTAIN, "contested": W_CONTESTED,
           "distance": W_DISTANCE, "disagreement": W_DISAGREEMENT}
REASON_SHARE = 0.2
"""A term is named as a reason when it makes up at least this share of the frame's doubt (the largest always)."""


FLAG_DOUBT = 0.2
"""A frame whose label doubt (its doubt without the unlabelled term, which coverage already judges) reaches this
is flagged "correct me". Measured by ``tools/bench_effort.py`` (realistic yard, 3 trials x 120 frames, keys every
12th-33rd frame): at 480x270 no frame fell below 99 % accuracy, and the label doubts of 1011 frames reached at most
0.199, so a lower threshold only flags frames that are right; at 240x135 the 30 frames below 99 % (98.7-99.0 %)
had a median label doubt of 0.114 against 0.087 for the others, and a threshold that flagged 90 %
of them also flagged 36 % of the others: there, the doubt does not tell them apart."""


@dataclass(frozen=True)
class ReviewParams(Params):
    top: int = param(10, "Frames of the queue to show (review.json ranks them all).", ge=1, record=False)
    spacing: int = param(5, "Frames within this distance of a frame already queued wait for a later turn.", ge=0)
    coverage: float = param(0.95, "A frame labelled over less of its whole frame is flagged: draw me.", gt=0.0,
                            le=1.0)
    flag_doubt: float = param(FLAG_DOUBT, "A frame whose doubt about its labels reaches this is flagged: correct me.",
                              gt=0.0)


@dataclass
class TrialReview(Report):
    trial: str
    frames: int
    key_frames: int
    queue: list[dict[str, Any]] = field(default_factory=list)
    flagged: list[int] = field(default_factory=list)  #: frames that need a person, in queue order (none: done)


@dataclass
class ReviewReport(Report):
    trials: list[TrialReview] = field(default_factory=list)


def _reason(name: str, value: float) -> str:
    return {"unlabelled": f"{value:.1%} unlabelled",
            "uncertain": f"mean confidence {1.0 - value:.2f}",
            "contested": f"{value:.1%} contested",
            "distance": "far from a key" if value >= 1 else f"{value:.0%} of the window from a key",
            "disagreement": f"its keys disagree ({value:.1%})"}[name]


def doubt_terms(report: dict[str, Any]) -> dict[int, dict[str, float]]:
    """{frame: terms} for the non-key frames of a ``propagation.json`` report (see the module doc)."""
    window = int(report["parameters"]["window"])
    keys = sorted(int(k) for k in report["key_frames"])
    segment: dict[tuple[int, ...], float] = {}
    for f in report["frames"]:
        if not f["is_key"] and len(f["keys"]) > 1:
            k = tuple(f["keys"])
            segment[k] = max(segment.get(k, 0.0), float(f["contested"]))
    out = {}
    for f in report["frames"]:
        if f["is_key"]:
            continue
        i = int(f["frame"])
        d = min((abs(i - k) for k in keys), default=window)
        out[i] = {"unlabelled": 1.0 - float(f["coverage"]),
                  "uncertain": 1.0 - float(f["mean_confidence"]) if f["coverage"] > 0 else 1.0,
                  "contested": float(f["contested"]),
                  "distance": min(d / window, 1.0),
                  "disagreement": segment.get(tuple(f["keys"]), 0.0)}
    return out


def doubt_of(terms: dict[str, float]) -> float:
    return sum(WEIGHTS[k] * v for k, v in terms.items())


def rank_queue(doubt: dict[int, float], spacing: int) -> list[int]:
    """Frames by doubt (highest first, then lower frame); a frame within ``spacing`` of one taken in the current
    pass waits for the next pass."""
    left = sorted(doubt, key=lambda i: (-doubt[i], i))
    order: list[int] = []
    while left:
        taken: list[int] = []
        rest = []
        for i in left:
            if any(abs(i - j) <= spacing for j in taken):
                rest.append(i)
            else:
                taken.append(i)
        order += taken
        left = rest
    return order


def review_trial(trial: Trial, params: ReviewParams) -> dict[str, Any]:
    """The review.json content of one trial (from its propagation.json)."""
    path = trial.dir / "propagation.json"
    if not path.is_file():
        raise CtemError(f"{path}: file not found: run ctem propagate-labels first")
    report = read_json(path, "propagation")
    keys_now = trial.frames_in("annotations")
    if sorted(report["key_frames"]) != keys_now:
        raise CtemError(f"{path}: field key_frames {report['key_frames']} differs from the annotated frames "
                        f"{keys_now} of {trial.folder('annotations')}: run ctem propagate-labels again")
    terms = doubt_terms(report)
    doubt = {i: doubt_of(t) for i, t in terms.items()}
    coverage = {int(f["frame"]): {k: f[k] for k in ("coverage", "coverage_valid_depth") if k in f}
                for f in report["frames"]}
    frames = []
    for rank, i in enumerate(rank_queue(doubt, params.spacing), 1):
        parts = sorted(((WEIGHTS[k] * v, k) for k, v in terms[i].items()), reverse=True)
        total = doubt[i]
        reasons = [_reason(k, terms[i][k]) for n, (c, k) in enumerate(parts)
                   if c > 0 and (n == 0 or c >= REASON_SHARE * total)]
        entry = {"frame": i, "doubt": round(total, 6), "rank": rank, "reasons": reasons,
                 "terms": {k: round(v, 6) for k, v in terms[i].items()}, **coverage[i]}
        entry["flag"] = frame_flag(entry, params.coverage, params.flag_doubt)
        frames.append(entry)
    return {"version": 1, "trial": trial.id, "ctem_version": __version__,
            "parameters": {"spacing": params.spacing, "weights": dict(WEIGHTS), "coverage": params.coverage,
                           "flag_doubt": params.flag_doubt},
            "num_frames": int(report["num_frames"]), "key_frames": [int(k) for k in report["key_frames"]],
            "frames": frames}


def run_review(
    collection: Path | str, *, params: ReviewParams, trials: Sequence[str] | None = None, overwrite: bool = False
) -> ReviewReport:
    """Rank the propagated frames of every (named) trial by doubt; write ``trials/<t>/review.json``.

    Everything is checked (propagation reports present and current, outputs absent unless ``overwrite``)
    before anything is written.
    """
    coll = Collection.open(collection)
    selected = coll.trials(list(trials) if trials else None)
    out = ReviewReport()
    with reading_trials((t.dir for t in selected), "review-queue"):  # labels and their report of one propagation
        todo = []
        for trial in selected:
            check_overwrite(trial.dir / REVIEW_NAME, overwrite)
            todo.append((trial, review_trial(trial, params)))
        for trial, obj in todo:
            write_json(trial.dir / REVIEW_NAME, obj, SCHEMA)
            out.trials.append(TrialReview(trial.id, obj["num_frames"], len(obj["key_frames"]), obj["frames"],
                                          [f["frame"] for f in obj["frames"] if f["flag"]]))
    return out


# --- one round of the loop, with ground truth as the annotator (ctem demo, tools/bench_review.py) ------------
def repropagate(collection: Path | str, trials: Sequence[str]) -> None:
    """Propagate ``trials`` again (replacing their outputs) with the parameters their propagation.json records."""
    coll = Collection.open(collection)
    for t in trials:
        recorded = read_json(coll.trial(t).dir / "propagation.json", "propagation")["parameters"]
        # the record holds more than the parameters (where the time offset and smoothing came from)
        params = PropagationParams.from_json(recorded, unknown="ignore", workers=min(2, available_cpus()))
        propagate_collection(collection, params=params, trials=[t], overwrite=True)


def correct_from_ground_truth(collection: Path | str, trial: str, frames: Sequence[int], work: Path) -> list[int]:
    """What an annotator does, with the ground truth as the person: export ``frames`` of ``trial`` as a folder
    task with pre-labels into ``work`` (a folder that must not exist), replace every pre-label by the frame's
    ``ground_truth/`` labels, import the task. Returns the frames that became key frames."""
    coll = Collection.open(collection)
    t = coll.trial(trial)
    listed = ",".join(str(int(k)) for k in frames)
    prelabel = "labels" if all(t.frame_path("labels", k).is_file() for k in frames) else "none"  # a first key
    export_annotation(collection, work, trial=trial,
                      params=ExportParams(frames=listed, format="folder", prelabel=prelabel))
    for f in read_json(work / "task.json", "task")["files"]:
        write_label(work / f["annotation"], read_label(t.frame_path("ground_truth", f["frame"])))
    return import_annotations(work, collection)


def frame_scores(collection: Path | str, trial: str) -> dict[int, dict[str, Any]]:
    """Per frame of a synthetic trial: ``deficit`` (share of its in-view (valid-depth) pixels whose label is
    wrong or missing, against ``ground_truth/``) and ``is_key``. Accuracy x coverage of a frame is 1 - deficit."""
    t = Collection.open(collection).trial(trial)
    keys = set(t.frames_in("annotations"))
    out = {}
    with Recording(t.recording_path) as rec:
        for i in range(rec.num_frames):
            valid = rec.depth_raw(i) > 0
            n = int(np.count_nonzero(valid))
            wrong = read_label(t.frame_path("labels", i)) != read_label(t.frame_path("ground_truth", i))
            out[i] = {"deficit": float(np.count_nonzero(wrong & valid)) / n if n else 0.0, "is_key": i in keys}
    return out


def mean_accuracy_coverage(collection: Path | str, trials: Sequence[str]) -> float:
    """Mean over every frame of the trials of accuracy x coverage (correct in-view pixels / in-view pixels)."""
    scores = [1.0 - s["deficit"] for t in trials for s in frame_scores(collection, t).values()]
    return float(np.mean(scores))


def even_frames(num_frames: int, keys: Sequence[int], n: int) -> list[int]:
    """``n`` non-key frames spread evenly over a trial (the usual alternative to a review queue)."""
    free = [i for i in range(num_frames) if i not in set(keys)]
    out: list[int] = []
    for j in range(n):
        target = (j + 0.5) * num_frames / n
        best = min((i for i in free if i not in out), key=lambda i: (abs(i - target), i))
        out.append(best)
    return sorted(out)


@dataclass
class RoundReport(Report):
    """One round of the loop: accuracy x coverage over every frame of the trials before and after."""

    trials: list[str]
    corrected: dict[str, list[int]]
    before: float
    after: float

    @property
    def gain(self) -> float:
        return self.after - self.before


def review_round(collection: Path | str, work: Path, *, top: int, trials: Sequence[str] | None = None,
                 frames: dict[str, list[int]] | None = None) -> RoundReport:
    """Rank, correct the first ``top`` frames of each trial's review queue from ground truth (or the given
    ``frames`` per trial), import them, propagate again; ``work``: a folder for the tasks (must not exist)."""
    coll = Collection.open(collection)
    ids = list(trials) if trials else coll.trial_ids()
    before = mean_accuracy_coverage(collection, ids)
    if frames is None:
        report = run_review(collection, params=ReviewParams(top=top), trials=ids, overwrite=True)
        frames = {t.trial: sorted(f["frame"] for f in t.queue[:top]) for t in report.trials}
    work.mkdir(parents=True)
    done = {t: correct_from_ground_truth(collection, t, frames[t], work / t) for t in ids}
    repropagate(collection, ids)
    return RoundReport(ids, done, before, mean_accuracy_coverage(collection, ids))


def label_doubt(f: dict[str, Any]) -> float:
    """A queued frame's doubt without its unlabelled term: the doubt about the labels it has."""
    return float(f["doubt"]) - W_UNLABELLED * float(f["terms"]["unlabelled"])


def frame_coverage(f: dict[str, Any]) -> float:
    """A queued frame's labelled share of the whole frame (from its unlabelled term where an older file lacks
    ``coverage``)."""
    return float(f.get("coverage", 1.0 - f["terms"]["unlabelled"]))


def frame_flag(f: dict[str, Any], coverage: float = 0.95, doubt: float = FLAG_DOUBT) -> str | None:
    """Whether a queued frame needs a person: ``"draw"`` when it is labelled over less than ``coverage`` of the
    whole frame (what is missing, propagation knows exactly), ``"correct"`` when its label doubt
    (:func:`label_doubt`) reaches ``doubt``, else None."""
    if frame_coverage(f) < coverage:
        return "draw"
    return "correct" if label_doubt(f) >= doubt else None


def flagged_frames(queue: Sequence[dict[str, Any]], coverage: float = 0.95,
                   doubt: float = FLAG_DOUBT) -> list[int]:
    """The frames of a review queue (``review.json``'s ``frames``) that need a person (:func:`frame_flag`), in
    queue order. An empty list: the trial is done."""
    return [int(f["frame"]) for f in queue if frame_flag(f, coverage, doubt)]


__all__ = ["FLAG_DOUBT", "REVIEW_NAME", "ReviewParams", "ReviewReport", "TrialReview", "W_CONTESTED",
           "W_DISAGREEMENT", "W_DISTANCE", "W_UNCERTAIN", "W_UNLABELLED", "RoundReport", "correct_from_ground_truth",
           "doubt_of", "doubt_terms", "even_frames", "flagged_frames", "frame_coverage", "frame_flag", "frame_scores",
           "label_doubt", "mean_accuracy_coverage", "rank_queue", "repropagate", "review_round", "review_trial",
           "run_review"]
