"""``ctem fit-properties``: in-situ N and phi per wheel sample of a collection's trials, the class under the
wheel from the trials' labels, a Gaussian per class by maximum likelihood, ``properties.json`` and Fig. 12.

Output folder ``OUT``: ``properties.json`` (schema ``properties``), ``histograms.png`` (Fig. 12: per class
histograms of N and phi with the fitted curves) and ``estimates.csv`` (every used sample: trial, wheel,
stamp, class, N, phi and, on synthetic data, the true values).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir
from ctem.io.classes import ClassMap
from ctem.io.csvfile import write_csv
from ctem.io.layout import LABEL_SOURCES, Collection, Trial
from ctem.io.recording import Recording
from ctem.properties.assign import classes_under_wheels, pick_label_source
from ctem.properties.fit import fit_gaussian
from ctem.properties.insitu import (
    CLASS_REASON,
    SKIP_REASONS,
    InSituConfig,
    WheelSamples,
    contact_points_world,
    estimate_in_situ,
)
from ctem.properties.params import AUTO, FitParams
from ctem.properties.plots import plot_histograms
from ctem.properties.table import ClassProperties, PropertyTable, class_map_prior, save_properties
from ctem.stage import Report, not_in_json
from ctem.terramech.wheel import SoilParams

log = logging.getLogger(__name__)

NOT_DRIVABLE_REASON = "class not drivable (values come from the class map)"
FEW_REASON = "class with fewer than min_samples usable samples (values come from the class map)"
PROPERTIES_FILE = "properties.json"
HISTOGRAMS_FILE = "histograms.png"
ESTIMATES_FILE = "estimates.csv"


@dataclass
class TrialEstimates:
    """One trial's in-situ samples with the class under each wheel sample."""

    trial: str
    label_source: str
    samples: dict[str, WheelSamples]
    classes: dict[str, np.ndarray]  #: wheel -> (M,) class id (ignore index where unknown)
    skipped: dict[str, int] = field(default_factory=dict)
    wheel: dict = field(default_factory=dict)  #: the wheels' geometry (WheelParams as a dict)


def trial_estimates(
    trial: Trial,
    classes: ClassMap,
    label_source: str = AUTO,
    config: InSituConfig | None = None,
    soil: SoilParams | None = None,
) -> TrialEstimates | None:
    """In-situ estimates of one trial (None if its recording has no wheel logs)."""
    cfg = config or InSituConfig()
    with Recording(trial.recording_path) as rec:
        log = rec.wheels()
        if log is None:
            return None
        traj = rec.trajectory(cfg.max_pose_gap)
        kind = pick_label_source(trial, label_source)
        have, pos, _ = contact_points_world(log, traj, cfg.max_pose_gap)
        under, _ = classes_under_wheels(rec, trial, classes, log.stamp, pos, have, kind)
    samples = estimate_in_situ(log, traj, under, cfg, soil)
    skipped = dict.fromkeys(SKIP_REASONS, 0)
    skipped[CLASS_REASON] = 0
    skipped[NOT_DRIVABLE_REASON] = 0
    drivable = _drivable_ids(classes)
    for name, s in samples.items():
        for r, n in s.skipped.items():
            skipped[r] += n
        unknown = s.ok & (under[name] == classes.ignore_index)
        skipped[CLASS_REASON] += int(unknown.sum())
        not_drivable = s.ok & ~unknown & ~np.isin(under[name], drivable)
        skipped[NOT_DRIVABLE_REASON] += int(not_drivable.sum())
        s.ok = s.ok & ~unknown & ~not_drivable
    return TrialEstimates(trial.id, kind, samples, under, skipped, log.wheel.to_dict())


def _drivable_ids(classes: ClassMap) -> list[int]:
    return [c.id for c in classes.classes if c.properties is None or c.properties.get("drivable", True)]


def fit_table(
    classes: ClassMap, N: np.ndarray, phi: np.ndarray, cls: np.ndarray, min_samples: int = 30
) -> tuple[PropertyTable, dict[str, int]]:
    """Per-class fits of used samples (n,) -> (table without meta, samples per class name)."""
    rows = []
    counts = {}
    for c in classes.classes:
        sel = cls == c.id
        n = int(sel.sum())
        counts[c.name] = n
        drivable = c.properties is None or bool(c.properties.get("drivable", True))
        if not drivable:
            rows.append(class_map_prior(c, "not drivable: values from the class map"))
        elif n < min_samples:
            rows.append(class_map_prior(c, f"{n} usable in-situ sample(s), fewer than min_samples {min_samples}: "
                                  f"values from the class map"))
        else:
            n_mu, n_sd = fit_gaussian(N[sel])
            p_mu, p_sd = fit_gaussian(phi[sel])
            rows.append(ClassProperties(c.id, c.name, True, "fit", n, n_mu, n_sd, p_mu, p_sd))
    return PropertyTable(tuple(rows)), counts


@dataclass
class FitReport(Report):
    """What ``ctem fit-properties`` fitted: the table with its ``meta`` (which is what ``properties.json``
    holds, skip counts included) and where it was written."""

    table: PropertyTable = not_in_json()
    path: Path = not_in_json()

    def to_json(self) -> dict:
        return self.table.to_json()


@dataclass
class _UsedSamples:
    """The usable wheel samples of all trials, concatenated (n,), and what was counted on the way."""

    columns: dict[str, np.ndarray]  #: trial, wheel, stamp, class, N, phi (and tN, tphi with truth)
    has_truth: bool
    total: int
    skipped: dict[str, int]
    seen: int  #: samples with a known class and a true class
    agree: int  #: of them, where the two agree


def fit_properties(
    collection: Path | str,
    out: Path | str,
    *,
    params: FitParams | None = None,
    trials: list[str] | None = None,
    overwrite: bool = False,
) -> FitReport:
    """Fit per-class N and phi distributions from a collection's wheel logs; write ``OUT`` (see module doc)."""
    p = params if params is not None else FitParams()
    coll = Collection.open(collection)
    classes = coll.classes
    results, no_wheels, no_labels = _estimate_trials(coll, trials, p)
    used = _used_samples(results, classes)
    table, _ = fit_table(classes, used.columns["N"], used.columns["phi"], used.columns["class"], p.min_samples)
    # samples of classes that fell back to the class map are not part of any fit: count them as skipped
    fitted = [c.id for c in table.classes if c.source == "fit"]
    keep = np.isin(used.columns["class"], fitted)
    used.skipped[FEW_REASON] = int((~keep).sum())
    cat = {k: v[keep] for k, v in used.columns.items()}
    meta = _meta(coll, classes, results, no_wheels, no_labels, used, cat, p)
    table = PropertyTable(table.classes, meta)
    out = Path(out)
    N, phi, cls = cat["N"], cat["phi"], cat["class"]
    with atomic_dir(out, overwrite) as tmp:
        save_properties(tmp / PROPERTIES_FILE, table)
        by_class = {c.name: (N[cls == c.id], phi[cls == c.id]) for c in classes.classes}
        plot_histograms(by_class, table, tmp / HISTOGRAMS_FILE)
        _write_estimates(tmp / ESTIMATES_FILE, cat, used.has_truth)
    log.info(f"fitted {sum(c.source == 'fit' for c in table.classes)} class(es) from {N.size} of {used.total} wheel "
             f"samples; wrote {out}")
    return FitReport(PropertyTable(table.classes, meta, str(out / PROPERTIES_FILE)), out / PROPERTIES_FILE)


def _estimate_trials(
    coll: Collection, trials: list[str] | None, p: FitParams
) -> tuple[list[TrialEstimates], list[str], list[str]]:
    """In-situ estimates of every trial that has wheel logs and labels; (estimates, without wheel logs,
    without labels)."""
    results: list[TrialEstimates] = []
    no_wheels: list[str] = []
    no_labels: list[str] = []
    for trial in track(coll.recorded_trials(trials, stage="fit-properties"), "in-situ estimates"):
        if p.label_source == AUTO and not any(trial.frames_in(k) for k in LABEL_SOURCES):
            no_labels.append(trial.id)
            log.warning(f"{trial.dir}: no label maps ({', '.join(k + '/' for k in LABEL_SOURCES)}); trial skipped")
            continue
        te = trial_estimates(trial, coll.classes, p.label_source, p.insitu, p.soil)
        if te is None:
            no_wheels.append(trial.id)
            log.warning(f"{trial.recording_path}: no wheel logs (/wheels); trial skipped")
            continue
        results.append(te)
    if not results:
        raise CtemError(f"{coll.root}: no trial has both wheel logs (/wheels in recording.h5) and label maps")
    return results, no_wheels, no_labels


def _used_samples(results: list[TrialEstimates], classes: ClassMap) -> _UsedSamples:
    """Concatenate the usable samples of every trial and wheel; sum the skip counts; check the labels."""
    parts: dict[str, list] = {k: [] for k in ("trial", "wheel", "stamp", "class", "N", "phi", "tN", "tphi")}
    skipped: dict[str, int] = {}
    total = agree = seen = 0
    has_truth = True
    for te in results:
        for r, n in te.skipped.items():
            skipped[r] = skipped.get(r, 0) + n
        for name, s in te.samples.items():
            total += s.stamp.size
            cls = te.classes[name]
            ok = s.ok
            n_ok = int(ok.sum())
            parts["trial"] += [te.trial] * n_ok
            parts["wheel"] += [name] * n_ok
            parts["stamp"].append(s.stamp[ok])
            parts["class"].append(cls[ok])
            parts["N"].append(s.N[ok])
            parts["phi"].append(s.phi[ok])
            tc = s.truth.get("truth_class")
            if tc is not None:
                known = cls != classes.ignore_index
                seen += int(known.sum())
                agree += int((cls[known] == tc[known]).sum())
            if "truth_N" in s.truth and "truth_phi" in s.truth:
                parts["tN"].append(s.truth["truth_N"][ok])
                parts["tphi"].append(s.truth["truth_phi"][ok])
            else:
                has_truth = False
    columns = {k: np.concatenate(v) if k not in ("trial", "wheel") else np.asarray(v, str)
               for k, v in parts.items() if k not in ("tN", "tphi") or has_truth}
    return _UsedSamples(columns, has_truth, total, skipped, seen, agree)


def _meta(coll: Collection, classes: ClassMap, results: list[TrialEstimates], no_wheels: list[str],
          no_labels: list[str], used: _UsedSamples, cat: dict[str, np.ndarray], p: FitParams) -> dict:
    """Everything of ``properties.json`` but the classes: the data, the estimator and the checks."""
    cls = cat["class"]
    truth = {}
    if used.has_truth:
        for k in np.unique(cls):
            sel = cls == k
            truth[int(k)] = [np.stack([cat["tN"][sel], cat["tphi"][sel]])]
    seen, agree = used.seen, used.agree
    return {
        "generator": "ctem fit-properties",
        "class_map": classes.name,
        "units": {"N": "1", "phi": "deg"},
        "data": {
            "collection": str(coll.root),
            "trials": [te.trial for te in results],
            "trials_without_wheel_logs": no_wheels,
            "trials_without_labels": no_labels,
            "label_source": {te.trial: te.label_source for te in results},
            "wheel_samples": int(used.total),
            "used_samples": int(cls.size),
            "skipped": used.skipped,
        },
        "estimator": {
            "model": "paper eq. 6 with the corrected f2 (NOTES section 3), SI units; slip eq. 10 from mocap",
            "fit": "Gaussian maximum likelihood per class (eq. 4-5: mean and population variance)",
            "min_samples": int(p.min_samples),
            "wheel_by_trial": {te.trial: te.wheel for te in results},
            "soil": p.soil.to_dict(),
            "in_situ": p.insitu.to_dict(),
        },
        "label_check": {"samples": seen, "agreement": (agree / seen) if seen else None} if seen or agree else None,
        "truth_check": _truth_check(classes, truth) if used.has_truth and truth else None,
    }


def _write_estimates(path: Path, cat: dict[str, np.ndarray], has_truth: bool) -> None:
    """``estimates.csv``: every used sample (trial, wheel, stamp, class, N, phi; true values on synthetic data)."""
    header = ["trial", "wheel", "stamp", "class", "N", "phi_deg"]
    if has_truth:
        header += ["truth_N", "truth_phi_deg"]

    def rows():
        for i in range(cat["N"].size):
            row = [cat["trial"][i], cat["wheel"][i], f"{cat['stamp'][i]:.4f}", str(int(cat["class"][i])),
                   f"{cat['N'][i]:.6f}", f"{cat['phi'][i]:.4f}"]
            if has_truth:
                row += [f"{cat['tN'][i]:.6f}", f"{cat['tphi'][i]:.4f}"]
            yield row

    write_csv(path, header, rows())


def _truth_check(classes: ClassMap, truth: dict[int, list[np.ndarray]]) -> dict:
    out = {}
    for c in classes.classes:
        if c.id in truth:
            a = np.concatenate(truth[c.id], axis=1)
            out[c.name] = {
                "samples": int(a.shape[1]),
                "N": {"mu": float(a[0].mean()), "sigma": float(a[0].std())},
                "phi": {"mu": float(a[1].mean()), "sigma": float(a[1].std())},
            }
    return out


__all__ = ["ESTIMATES_FILE", "HISTOGRAMS_FILE", "PROPERTIES_FILE", "FitReport", "TrialEstimates", "fit_properties",
           "fit_table", "trial_estimates"]
