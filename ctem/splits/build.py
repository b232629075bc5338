"""``ctem build-splits``: a collection to a CTEM dataset split by trial, thinned of near-duplicates.

Steps:

1. per trial, the candidate frames and their selection, then the frames that are near-duplicates of other
   trials' frames dropped (:mod:`ctem.splits.plan`);
2. assignment of whole trials to train / val / test (:mod:`ctem.splits.assign`), partial trials in train;
3. the dataset is written atomically (:mod:`ctem.splits.write`; see :mod:`ctem.splits` for the layout), with
   ``splits.json`` (:meth:`SplitsReport.to_json`), ``stats.json``, ``class_proportions.png`` (bar chart) and
   optional HDF5 packs. Nothing is printed: the command line renders the :class:`SplitsReport`.

Image-only trials (``ctem import-images``: ``images/`` + ``annotations/``, no recording) mix freely with
recorded ones. Their candidates are all their images; having no poses, they are thinned by image similarity
alone (``dropped_still`` is 0; the trial row says ``"thinning": "similarity"``). Their full labels come from
the ``label_source`` folder when they have one, else from ``annotations/`` (every frame of an image-only
trial is labelled by a person, and they have no propagated ``labels/``): the trial row's ``label_source``
says so. Their images may differ in size, from trial to trial and frame to frame (only ``pack`` needs one
size per split).

Same inputs and seed, same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, check_overwrite
from ctem.io.layout import Collection
from ctem.io.schema import write_json
from ctem.io.trial_lock import reading_trials
from ctem.splits.assign import SPLITS, Assignment, Unit, assign_trials
from ctem.splits.candidates import scratch_rows
from ctem.splits.params import DEFAULT_RATIOS, RATIO_SLACK, SplitParams
from ctem.splits.plan import TrialPlan, drop_cross_trial, pack_size_conflict, plan_trial
from ctem.splits.similarity import DESCRIPTION
from ctem.splits.write import CHART, dataset_stats, plot_class_proportions, write_packs, write_samples
from ctem.stage import ParamError, Report


@dataclass
class SplitsReport(Report):
    """What :func:`build_splits` wrote; :meth:`to_json` is the content of ``splits.json``."""

    out: Path
    trials: dict[str, list[str]]  #: split -> trial ids
    images: dict[str, int]  #: split -> samples
    achieved: dict[str, float]  #: split -> share of the images
    stats: dict[str, Any]  #: the content of stats.json
    assignment: Assignment
    trial_rows: list[dict[str, Any]]  #: per trial: kind, split, frames, candidates, kept, dropped_*
    chart: Path
    packs: list[Path]
    collection: str  #: the collection's absolute path
    parameters: dict[str, Any]  #: the parameters as splits.json records them, with the assignment
    samples: list[dict[str, Any]]  #: every sample written

    def to_json(self) -> dict[str, Any]:
        return {"version": 1, "collection": self.collection, "parameters": self.parameters,
                "samples": self.samples, "trials": self.trial_rows}


def _check_out(collection: Path, out: Path) -> None:
    c, o = collection.resolve(), out.resolve()
    if o == c or o in c.parents or (c / "trials") in (o, *o.parents):
        raise CtemError(f"{out}: the dataset folder must not be the collection {collection}, hold it, "
                        "or lie inside its trials/ folder")


def _open(collection: Path, out: Path, params: SplitParams, overwrite: bool) -> Collection:
    """The collection, checked: class ids 0..K-1, known partial trials, enough trials for three splits."""
    coll = Collection.open(collection)
    _check_out(collection, out)
    check_overwrite(out, overwrite)
    classes = coll.classes
    if sorted(classes.ids) != list(range(classes.num_classes)):
        raise CtemError(f"{coll.classes_path}: a dataset needs class ids 0..K-1, got {classes.ids}")
    trials = coll.trials()
    partial = sorted(set(params.partial_trials))
    for t in (*partial, *params.val_trials, *params.test_trials):
        coll.trial(t)  # a clear error for an unknown id
    n_free = len(trials) - len(partial)
    if len(trials) < len(SPLITS) or n_free < len(SPLITS) - (1 if partial else 0):
        raise CtemError(f"{collection}: {len(trials)} trial(s) ({len(partial)} partial, train only) cannot fill "
                        f"{len(SPLITS)} splits; every split needs a whole trial of its own, val and test "
                        "fully labelled ones")
    return coll


def _assign(collection: Path, plans: list[TrialPlan], params: SplitParams) -> Assignment:
    """Assign the trials with frames left to splits (sets each plan's ``split``)."""
    empty = [p.trial.id for p in plans if not p.final]
    units = []
    for p in plans:
        fixed = params.fixed_split(p.trial.id, p.kind)
        if p.final:
            units.append(Unit(p.trial.id, len(p.final), p.class_pixels, fixed))
        elif fixed in ("val", "test"):
            raise CtemError(f"{collection}: trial {p.trial.id} is fixed to {fixed} but has no frames left to give it")
    try:
        assignment = assign_trials(units, params.ratios, seed=params.seed, slack=RATIO_SLACK)
    except CtemError as e:
        why = f" (trials {', '.join(empty)} are near-duplicates of other trials throughout)" if empty else ""
        raise CtemError(f"{collection}: {e}{why}") from None
    for p in plans:
        p.split = assignment.splits.get(p.trial.id)
    return assignment


def _parameters(params: SplitParams, assignment: Assignment, achieved: dict[str, float]) -> dict[str, Any]:
    """The ``parameters`` of ``splits.json``."""
    return {
        "ratios": [float(r) for r in params.ratios],
        "min_translation": float(params.min_translation),
        "min_rotation": float(params.min_rotation),
        "max_similarity": float(params.max_similarity),
        "similarity": DESCRIPTION,
        "partial_trials": sorted(set(params.partial_trials)),
        # the fixed trials only where given: a dataset built without them has the bytes it had before they existed
        **({"val_trials": sorted(set(params.val_trials))} if params.val_trials else {}),
        **({"test_trials": sorted(set(params.test_trials))} if params.test_trials else {}),
        "label_source": params.label_source,
        "seed": int(params.seed),
        "ratio_slack": RATIO_SLACK,
        "pack": list(params.pack_splits),
        "assignment": {"method": assignment.method, "ratio_error": assignment.ratio_error,
                       "best_ratio_error": assignment.best_ratio_error,
                       "class_distance": assignment.class_distance, "achieved_ratios": achieved},
    }


def build_splits(collection: Path | str, out: Path | str, *, params: SplitParams | None = None,
                 overwrite: bool = False) -> SplitsReport:
    """Build a dataset from ``collection`` into ``out`` (see the module docstring and :class:`SplitParams`);
    ``overwrite`` replaces an existing ``out``."""
    params = SplitParams() if params is None else params
    collection, out = Path(collection), Path(out)
    coll = _open(collection, out, params, overwrite)
    with reading_trials((t.dir for t in coll.trials()), "build-splits"):
        classes = coll.classes
        partial = set(params.partial_trials)

        with scratch_rows() as thumbs:  # the kept frames' thumbnails, on disk for the run (memory stays flat)
            plans = [plan_trial(t, "partial" if t.id in partial else "full", classes, params, store=thumbs)
                     for t in track(coll.trials(), "select frames")]
            drop_cross_trial(plans, float(params.max_similarity), store=thumbs)
        assignment = _assign(collection, plans, params)
        for s in params.pack_splits:  # say so before anything is written
            why = pack_size_conflict(plans, s)
            if why:
                raise ParamError("pack", f"{s}: {why}; leave {s} out (or import the image sets tiled to one size); "
                                         f"dataset {out}")
        images = {s: sum(len(p.final) for p in plans if p.split == s) for s in SPLITS}
        total = sum(images.values())
        achieved = {s: images[s] / total for s in SPLITS}

        with atomic_dir(out, overwrite) as tmp:
            classes.save(tmp / "classes.json")
            samples, counts = write_samples(tmp, plans, classes)
            stats = dataset_stats(classes, plans, counts)
            write_json(tmp / "stats.json", stats, "stats")
            report = SplitsReport(
                out=out, trials={s: [p.trial.id for p in plans if p.split == s] for s in SPLITS}, images=images,
                achieved=achieved, stats=stats, assignment=assignment, trial_rows=[p.row() for p in plans],
                chart=out / CHART, packs=[out / "pack" / f"{s}.h5" for s in params.pack_splits],
                collection=str(collection.resolve()), parameters=_parameters(params, assignment, achieved),
                samples=samples)
            write_json(tmp / "splits.json", report.to_json(), "splits")
            plot_class_proportions(stats, tmp / CHART)
            write_packs(tmp, params.pack_splits, samples, classes)
        return report


__all__ = ["DEFAULT_RATIOS", "RATIO_SLACK", "SplitParams", "SplitsReport", "build_splits"]
