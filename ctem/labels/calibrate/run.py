"""The trials of a collection calibrated together (one rig: one extrinsic, one clock offset per trial); the report
``trials/<t>/calibrate.json`` and the picture ``calibrate.png`` beside each recording, and with ``store`` the
estimate written into each recording (atomically), refused where the recording changed since the estimate."""

from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ctem.errors import CtemError
from ctem.io.atomic import check_overwrite, write_bytes
from ctem.io.layout import Collection
from ctem.io.recording import Recording, rewrite_recording
from ctem.io.schema import write_json
from ctem.labels.calibrate.observe import Observability, estimate, parameter_names
from ctem.labels.calibrate.params import CalibrateParams
from ctem.labels.calibrate.problem import NX, REGISTRATION, TrialProblem, extrinsic
from ctem.labels.calibrate.solve import GOAL, UNITS, Scales, Solution, consistency, cost, self_support, trial_index
from ctem.stage import Report, not_in_json

log = logging.getLogger(__name__)

REPORT_SCHEMA = "calibrate"
REPORT_NAME = "calibrate.json"
PLOT_NAME = "calibrate.png"
CURVE_STEPS = 9
"""Points of the cost curve along each parameter (the picture)."""
REGISTRATION_PLAUSIBLE_PX = 5.0
"""Pixels (of the recording's focal length): a depth registration error beyond this (sensors are reported to leave
about one) says the photometric term misleads (colour not registered to depth, or exposed at another time): the
extrinsic estimated beside it is not stored."""


def implausible_registration(cal: TrialCalibration) -> str | None:
    """Why the trial's estimated registration is not believable (None when it is, or was not estimated)."""
    rows = [p for p in cal.parameters[REGISTRATION] if p["estimated"]]  # the rows are in a trial's x order
    worst = max((abs(p["estimate_rel"]) for p in rows), default=0.0)
    limit = float(np.degrees(REGISTRATION_PLAUSIBLE_PX / cal.focal_px)) if cal.focal_px > 0 else np.inf
    if worst <= limit:
        return None
    px = worst / limit * REGISTRATION_PLAUSIBLE_PX
    return (f"trial {cal.trial}: the depth registration came out at {worst:.2f} deg ({px:.0f} px), beyond the "
            f"{REGISTRATION_PLAUSIBLE_PX:g} px a sensor's misregistration could be: colour and depth disagree here "
            "in a way the photometric term cannot model (colour not registered to depth, or exposed at another "
            "time); calibrate with a photometric weight of 0 (depth only)")


def fingerprint(path: Path) -> dict[str, Any]:
    """Size, modification time (ns) and SHA-256 of the file: what ``store`` compares before writing."""
    st = path.stat()
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 22):
            h.update(chunk)
    return {"size": int(st.st_size), "mtime_ns": int(st.st_mtime_ns), "sha256": h.hexdigest()}


@dataclass
class TrialCalibration(Report):
    """One trial's part of the estimate; :meth:`to_json` is ``trials/<trial>/calibrate.json``."""

    trial: str
    recording: str
    recording_fingerprint: dict[str, Any]
    pooled_with: list[str]
    parameters: list[dict[str, Any]]
    T_body_camera_prior: np.ndarray
    T_body_camera: np.ndarray
    clock_offset_prior: float
    clock_offset: float
    clock_offset_stderr: float | None
    unobservable: list[str]
    consistency_before: float
    consistency_after: float
    curves: list[dict[str, Any]]
    iterations: int
    converged: bool
    at_edge: bool
    stored: bool = False
    params: dict[str, Any] = field(default_factory=dict)
    focal_px: float = not_in_json(default=0.0)  # the recording's own focal length (what a pixel is in degrees)

    def to_json(self) -> dict[str, Any]:
        return {
            "version": 1, "trial": self.trial, "recording": self.recording,
            "recording_fingerprint": self.recording_fingerprint, "pooled_with": self.pooled_with,
            "parameters": self.parameters,
            "T_body_camera": {"prior": self.T_body_camera_prior.tolist(), "estimate": self.T_body_camera.tolist()},
            "clock_offset_s": {"prior": self.clock_offset_prior, "estimate": self.clock_offset,
                               "stderr": self.clock_offset_stderr},
            "unobservable": self.unobservable,
            "consistency": {"before": self.consistency_before, "after": self.consistency_after},
            "curves": self.curves, "iterations": self.iterations, "converged": self.converged,
            "at_edge": self.at_edge, "stored": self.stored, "params": self.params,
        }


@dataclass
class CalibrateReport(Report):
    """The calibration of the chosen trials (``trials`` in order; each trial's :meth:`TrialCalibration.to_json`
    is its ``calibrate.json``) and the files written."""

    trials: list[TrialCalibration]
    written: list[Path] = not_in_json(default_factory=list)


def _curves(prob: TrialProblem, k: int, sol: Solution, obs: Observability, xk: np.ndarray, sc: Scales,
            names: list[str], n_trials: int) -> list[dict[str, Any]]:
    """The trial's mean robust cost along each free parameter of its own around the estimate."""
    support = self_support(prob, xk)
    n = len(support[0]) + (len(support[1]) if support[1] is not None else 0)
    out = []
    for i, gi in enumerate(trial_index(k, n_trials)):
        if not sol.free[gi]:
            continue
        se = obs.stderr[gi]
        span = max(4 * GOAL[i], 3 * se if se is not None else 0.0)
        xs = xk[i] + np.linspace(-span, span, CURVE_STEPS)
        vals = []
        for v in xs:
            y = xk.copy()
            y[i] = v
            vals.append(cost(prob, y, sc, support) / n)
        out.append({"parameter": names[gi], "unit": UNITS[i], "values": [float(v) for v in xs],
                    "cost": [float(c) for c in vals]})
    return out


def plot_calibration(cal: TrialCalibration, path: Path | str) -> None:
    """A picture of the robust cost along each parameter around the estimate (one panel each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(1, len(cal.curves))
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), dpi=100, squeeze=False)
    params = {p["name"]: p for p in cal.parameters}
    for ax, c in zip(axes.ravel(), cal.curves, strict=False):
        ax.plot(c["values"], c["cost"], "o-", ms=3, color="#4c72b0")
        p = params.get(c["parameter"], {})
        if p.get("estimate_rel") is not None:
            ax.axvline(p["estimate_rel"], color="#55a868", lw=1.2)
        ax.axvline(0.0, color="#c44e52", lw=0.8, ls="--")
        ax.set_title(c["parameter"], fontsize=8)
        ax.set_xlabel(f"change from the prior ({c['unit']})", fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(f"trial {cal.trial}: mean robust cost (green: estimate, red dashed: prior)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def _parameters(k: int, prob: TrialProblem, obs: Observability, sol: Solution, names: list[str],
                n_trials: int) -> list[dict]:
    """Table rows (the trial's NX parameters, in :func:`trial_index` order): name, unit, prior (absolute), estimate
    (absolute), change, standard error, observable."""
    T0 = prob.T0
    rows = []
    for i, gi in enumerate(trial_index(k, n_trials)):
        if i < 3 or i >= 7:
            prior, unit = 0.0, "deg"  # a rotation has no absolute value per axis: the change is what is reported
        elif i < 6:
            prior, unit = float(T0[i - 3, 3] * 1000.0), "mm"
        else:
            prior, unit = prob.offset0 * 1000.0, "ms"
        rel = float(obs.x[gi])
        rows.append({"name": names[gi], "unit": unit, "estimated": bool(sol.free[gi]), "prior": prior,
                     "estimate": prior + rel, "estimate_rel": rel, "stderr": obs.stderr[gi],
                     "observable": bool(obs.observable[gi]) if sol.free[gi] else False})
    return rows


def calibrate_trials(recordings: list[Path], trials: list[str], params: CalibrateParams) -> list[TrialCalibration]:
    """Calibrate the recordings together (one extrinsic; the priors must agree) and describe each trial's part."""
    probs, prints = [], []
    for path, t in zip(recordings, trials, strict=True):
        prints.append(fingerprint(path))
        with Recording(path) as rec:
            probs.append(TrialProblem(rec, search_s=params.search_s if params.clock else 0.0, max_dt=params.max_dt,
                                      points=params.points, max_pairs=params.max_pairs, max_frames=params.max_frames,
                                      photometric=params.photometric > 0, smooth=params.smooth,
                                      seed=params.seed, trial=t))
    for p in probs[1:]:
        if not np.allclose(p.T0, probs[0].T0, atol=1e-9):
            raise CtemError(f"{p.where}: /camera attribute T_body_camera differs from that of trial {probs[0].trial}; "
                            "pooled trials must share one rig (calibrate them separately)")
    sol, obs = estimate(probs, params)
    names = parameter_names(trials)
    out = []
    lim = np.array([params.search_deg, params.search_mm])
    rot, trans = np.linalg.norm(obs.x[:3]), np.linalg.norm(obs.x[3:6])
    n = len(probs)
    edge = bool(rot > lim[0] or trans > lim[1] or np.any(np.abs(obs.x[6 : 6 + n]) > params.search_s * 1000.0))
    for k, (p, fp) in enumerate(zip(probs, prints, strict=True)):
        xk = obs.x[trial_index(k, n)]
        T = extrinsic(p.T0, xk)
        off = p.offset0 + xk[6] / 1000.0
        se = obs.stderr[6 + k]
        cal = TrialCalibration(
            trial=p.trial, recording=str(recordings[k]), recording_fingerprint=fp, pooled_with=list(trials),
            parameters=_parameters(k, p, obs, sol, names, n), T_body_camera_prior=p.T0, T_body_camera=T,
            clock_offset_prior=p.offset0, clock_offset=off, clock_offset_stderr=None if se is None else se / 1000.0,
            unobservable=list(obs.directions), consistency_before=consistency(p, np.zeros(NX)),
            consistency_after=consistency(p, xk), curves=_curves(p, k, sol, obs, xk, sol.scales[k], names, n),
            iterations=sol.iterations, converged=sol.converged, at_edge=edge, params=params.to_json(),
            focal_px=float(p.K[0, 0] * p.factor),
        )
        out.append(cal)
    return out


def store_calibration(cal: TrialCalibration) -> None:
    """Write the estimate's T_body_camera and clock offset into the recording, atomically (a copy is changed,
    checked by opening it, then renamed onto the original); refused where the recording changed since the
    estimate (its size, time or digest differ)."""
    path = Path(cal.recording)
    now = fingerprint(path)
    if now != cal.recording_fingerprint:
        raise CtemError(f"{path}: the recording changed since the estimate (size, modification time or SHA-256 "
                        "differ); nothing stored: run ctem calibrate again")

    def edit(tmp: Path) -> None:
        with h5py.File(tmp, "r+") as f:
            f["camera"].attrs["T_body_camera"] = np.asarray(cal.T_body_camera, np.float64)
            f["camera"].attrs["clock_offset"] = float(cal.clock_offset)

    rewrite_recording(path, edit)
    cal.stored = True


def run_calibrate(collection: Path | str, *, params: CalibrateParams | None = None, trials: list[str] | None = None,
                  store: bool = False, overwrite: bool = False) -> CalibrateReport:
    """Calibrate the named trials (all with a recording when None) of a collection together; write each trial's
    ``calibrate.json`` and ``calibrate.png``; with ``store``, write the estimate into each recording (all
    fingerprints are checked before any is written)."""
    params = params or CalibrateParams()
    coll = Collection.open(collection)
    chosen = coll.recorded_trials(trials, stage="calibrate")
    for t in chosen:
        check_overwrite(t.dir / REPORT_NAME, overwrite)
        check_overwrite(t.dir / PLOT_NAME, overwrite)
    cals = calibrate_trials([t.recording_path for t in chosen], [t.id for t in chosen], params)
    for c in cals:
        if c.unobservable:
            log.warning(f"trial {c.trial}: not observable, kept at the prior: " + "; ".join(c.unobservable))
        if c.at_edge:
            log.warning(f"trial {c.trial}: the estimate lies beyond the search range (--search-mm, --search-deg, "
                        "--search-s); the true value may lie outside it")
        why = implausible_registration(c)
        if why and store:
            raise CtemError(f"{c.recording}: {why}; nothing stored")
        if why:
            log.warning(why)
    if store:
        for c in cals:
            if fingerprint(Path(c.recording)) != c.recording_fingerprint:
                raise CtemError(f"{c.recording}: the recording changed since the estimate (size, modification time "
                                "or SHA-256 differ); nothing stored: run ctem calibrate again")
        for c in cals:
            store_calibration(c)
    report = CalibrateReport(cals)
    for t, c in zip(chosen, cals, strict=True):
        write_json(t.dir / REPORT_NAME, c.to_json(), REPORT_SCHEMA)
        plot_calibration(c, t.dir / PLOT_NAME)
        report.written += [t.dir / REPORT_NAME, t.dir / PLOT_NAME]
    return report


__all__ = ["CURVE_STEPS", "PLOT_NAME", "REGISTRATION_PLAUSIBLE_PX", "REPORT_NAME", "REPORT_SCHEMA", "CalibrateReport",
           "TrialCalibration", "calibrate_trials", "fingerprint", "implausible_registration", "plot_calibration",
           "run_calibrate", "store_calibration"]
