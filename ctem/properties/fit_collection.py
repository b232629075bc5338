"""``ctem fit-properties``: in-situ N and phi per wheel sample of a collection's trials, the class under the
wheel from the trials' labels, a Gaussian per class by maximum likelihood, ``properties.json`` and Fig. 12.

Output folder ``OUT``: ``properties.json`` (schema ``properties``), ``histograms.png`` (Fig. 12: per class
histograms of N and phi with the fitted curves) and ``estimates.csv`` (every used sample: trial, wheel,
stamp, class, N, phi and, on synthetic data, the true values).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctem.console import info, track, warn
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, write_bytes
from ctem.io.classes import ClassMap
from ctem.io.layout import Collection, Trial
from ctem.io.recording import Recording
from ctem.properties.assign import LABEL_SOURCES, classes_under_wheels, pick_label_source
from ctem.properties.fit import fit_gaussian
from ctem.properties.insitu import (
    CLASS_REASON,
    SKIP_REASONS,
    InSituConfig,
    WheelSamples,
    contact_points_world,
    estimate_in_situ,
)
from ctem.properties.table import ClassProperties, PropertyTable, save_properties
from ctem.terramech.wheel import SoilParams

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
    label_source: str = "auto",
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


def _prior(c, note: str) -> ClassProperties:
    if c.properties is None:
        raise CtemError(f"class map: class {c.name!r} has no properties to fall back on ({note})")
    p = c.properties
    return ClassProperties(
        c.id, c.name, bool(p["drivable"]), "class map", 0, float(p["N"]["mu"]), float(p["N"]["sigma"]),
        float(p["phi"]["mu"]), float(p["phi"]["sigma"]), note,
    )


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
            rows.append(_prior(c, "not drivable: values from the class map"))
        elif n < min_samples:
            rows.append(_prior(c, f"{n} usable in-situ sample(s), fewer than min_samples {min_samples}: "
                                  f"values from the class map"))
        else:
            n_mu, n_sd = fit_gaussian(N[sel])
            p_mu, p_sd = fit_gaussian(phi[sel])
            rows.append(ClassProperties(c.id, c.name, True, "fit", n, n_mu, n_sd, p_mu, p_sd))
    return PropertyTable(tuple(rows)), counts


def fit_properties(
    collection: Path | str,
    out: Path | str,
    trials: list[str] | None = None,
    label_source: str = "auto",
    min_samples: int = 30,
    config: InSituConfig | None = None,
    soil: SoilParams | None = None,
    overwrite: bool = False,
) -> PropertyTable:
    """Fit per-class N and phi distributions from a collection's wheel logs; write ``OUT`` (see module doc)."""
    from ctem.properties.plots import plot_histograms

    cfg = config or InSituConfig()
    soil = soil or SoilParams()
    if min_samples < 2:
        raise CtemError(f"--min-samples must be at least 2, got {min_samples}")
    coll = Collection.open(collection)
    classes = coll.classes
    results: list[TrialEstimates] = []
    no_wheels = []
    no_labels = []
    wheel_params = {}
    for trial in track(coll.trials(trials), "in-situ estimates"):
        if label_source == "auto" and not any(trial.frames_in(k) for k in LABEL_SOURCES):
            no_labels.append(trial.id)
            warn(f"{trial.dir}: no label maps ({', '.join(k + '/' for k in LABEL_SOURCES)}); trial skipped")
            continue
        te = trial_estimates(trial, classes, label_source, cfg, soil)
        if te is None:
            no_wheels.append(trial.id)
            warn(f"{trial.recording_path}: no wheel logs (/wheels); trial skipped")
            continue
        results.append(te)
        wheel_params[trial.id] = te.wheel
    if not results:
        raise CtemError(f"{coll.root}: no trial has both wheel logs (/wheels in recording.h5) and label maps")

    parts: dict[str, list] = {k: [] for k in ("trial", "wheel", "stamp", "class", "N", "phi", "tN", "tphi")}
    skipped: dict[str, int] = {}
    total = 0
    agree = seen = 0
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
    cat = {k: np.concatenate(v) if k not in ("trial", "wheel") else np.asarray(v, str) for k, v in parts.items()
           if k not in ("tN", "tphi") or has_truth}
    table, _ = fit_table(classes, cat["N"], cat["phi"], cat["class"], min_samples)
    # samples of classes that fell back to the class map are not part of any fit: count them as skipped
    fitted = [c.id for c in table.classes if c.source == "fit"]
    keep = np.isin(cat["class"], fitted)
    skipped[FEW_REASON] = int((~keep).sum())
    cat = {k: v[keep] for k, v in cat.items()}
    N, phi, cls = cat["N"], cat["phi"], cat["class"]
    csv_rows = []
    for i in range(N.size):
        row = [cat["trial"][i], cat["wheel"][i], f"{cat['stamp'][i]:.4f}", str(int(cls[i])), f"{N[i]:.6f}",
               f"{phi[i]:.4f}"]
        if has_truth:
            row += [f"{cat['tN'][i]:.6f}", f"{cat['tphi'][i]:.4f}"]
        csv_rows.append(",".join(row))
    truth = {}
    if has_truth:
        for k in np.unique(cls):
            sel = cls == k
            truth[int(k)] = [np.stack([cat["tN"][sel], cat["tphi"][sel]])]
    meta = {
        "generator": "ctem fit-properties",
        "class_map": classes.name,
        "units": {"N": "1", "phi": "deg"},
        "data": {
            "collection": str(coll.root),
            "trials": [te.trial for te in results],
            "trials_without_wheel_logs": no_wheels,
            "trials_without_labels": no_labels,
            "label_source": {te.trial: te.label_source for te in results},
            "wheel_samples": int(total),
            "used_samples": int(N.size),
            "skipped": skipped,
        },
        "estimator": {
            "model": "paper eq. 6 with the corrected f2 (NOTES section 3), SI units; slip eq. 10 from mocap",
            "fit": "Gaussian maximum likelihood per class (eq. 4-5: mean and population variance)",
            "min_samples": int(min_samples),
            "wheel_by_trial": wheel_params,
            "soil": soil.to_dict(),
            "in_situ": cfg.to_dict(),
        },
        "label_check": {"samples": seen, "agreement": (agree / seen) if seen else None} if seen or agree else None,
        "truth_check": _truth_check(classes, truth) if has_truth and truth else None,
    }
    table = PropertyTable(table.classes, meta)
    out = Path(out)
    with atomic_dir(out, overwrite) as tmp:
        save_properties(tmp / PROPERTIES_FILE, table)
        by_class = {c.name: (N[cls == c.id], phi[cls == c.id]) for c in classes.classes}
        plot_histograms(by_class, table, tmp / HISTOGRAMS_FILE)
        header = "trial,wheel,stamp,class,N,phi_deg" + (",truth_N,truth_phi_deg" if has_truth else "")
        write_bytes(tmp / ESTIMATES_FILE, ("\n".join([header, *csv_rows]) + "\n").encode())
    info(f"fitted {sum(c.source == 'fit' for c in table.classes)} class(es) from {N.size} of {total} wheel "
         f"samples; wrote {out}")
    _print_table(table, skipped)
    return PropertyTable(table.classes, meta, str(out / PROPERTIES_FILE))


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


def _print_table(table: PropertyTable, skipped: dict[str, int]) -> None:
    from rich.table import Table

    from ctem.console import console, is_quiet

    if is_quiet():
        return
    t = Table(title="terrain properties per class")
    for col in ("class", "source", "samples", "N mu", "N sigma", "phi mu (deg)", "phi sigma (deg)"):
        t.add_column(col, justify="right" if col != "class" else "left")
    for c in table.classes:
        t.add_row(c.name, c.source, str(c.samples), f"{c.N_mu:.3f}", f"{c.N_sigma:.3f}", f"{c.phi_mu:.2f}",
                  f"{c.phi_sigma:.2f}")
    console.print(t)
    s = Table(title="skipped wheel samples")
    s.add_column("reason")
    s.add_column("samples", justify="right")
    for r, n in skipped.items():
        if n:
            s.add_row(r, str(n))
    console.print(s)
