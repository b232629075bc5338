"""``ctem evaluate-routes``: predicted properties of the route ahead against in-situ estimates (Fig. 14).

For each frame, the wheel contact points of the path the rover actually drives in the next ``lookahead``
seconds are projected into the image (visible: inside, in front, not hidden per the frame's depth); the
predicted mixture mean and std are read there and paired with the in-situ estimate (eq. 6) made when the
wheel gets there. Metrics (definitions in :mod:`ctem.properties.routes`, written into the output):
full-scale error and interval coverage per property, for the network and, beside it, for an oracle
segmentation (the ground-truth labels: one-hot probabilities), which separates segmentation error from
the property model's error. On synthetic data the in-situ estimates are also compared with the truth.

The steps: :func:`evaluate_routes` loads the network and the property table, pairs every usable trial's
route samples with what each frame predicted for them (``_score_trial``, per frame ``_frame_pairs``), scores
the pairs (``_metrics``) and writes the outputs (``_write_outputs``).

Output folder (optional): ``routes.json`` (schema ``routes``), ``route_<trial>.png`` (Fig. 14) and
``route_samples.csv`` (every pair).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ctem.console import track
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, check_overwrite
from ctem.io.classes import ClassMap
from ctem.io.csvfile import write_csv
from ctem.io.labels import read_label
from ctem.io.layout import LABEL_SOURCES, Collection, Trial
from ctem.io.recording import Recording
from ctem.io.schema import write_json
from ctem.properties.assign import frame_mocap_times, frame_poses, visible_pixels
from ctem.properties.fit_collection import TrialEstimates, trial_estimates
from ctem.properties.insitu import InSituConfig, WheelSamples
from ctem.properties.mixture import mixture, mixture_coverage
from ctem.properties.network import class_probabilities, load_network
from ctem.properties.params import AUTO, RouteParams
from ctem.properties.plots import plot_route
from ctem.properties.routes import (
    DEFINITIONS,
    FULL_SCALE,
    GAUSSIAN_NOMINAL_COVERAGE,
    PAPER,
    PROPERTIES,
    score_route,
)
from ctem.properties.table import load_properties
from ctem.stage import ParamError, Report, not_in_json

log = logging.getLogger(__name__)

ROUTES_FILE = "routes.json"
SAMPLES_FILE = "route_samples.csv"
ORACLE_SOURCES = tuple(sorted(LABEL_SOURCES, key=lambda k: k != "ground_truth"))
"""The label folders an oracle reads, the ground truth first (exact), then as :data:`LABEL_SOURCES`."""
PAIR_COLUMNS = ("trial", "wheel", "frame", "t", "delay", "u", "v")
"""The first columns of ``route_samples.csv``: where and when each pair was seen; the values follow."""


@dataclass
class RouteReport(Report):
    """The scores of ``ctem evaluate-routes``; :meth:`to_json` is what ``routes.json`` holds."""

    version: int
    generator: str
    collection: str
    trials: list[str]
    checkpoint: str
    properties: str
    lookahead_s: float
    full_scale: dict[str, list[float]]
    definitions: dict[str, str]
    paper: dict[str, dict[str, float]]
    gaussian_nominal_coverage: float
    counts: dict[str, int]
    network: dict | None
    oracle: dict | None
    network_on_oracle_pairs: dict | None
    per_wheel: dict[str, dict]
    in_situ_vs_truth: dict | None
    out: Path | None = not_in_json(None)


@dataclass
class _Model:
    """The network and the per-class property arrays (K,) it is read through."""

    network: Any
    size: tuple[int, int] | None
    arrays: dict[str, np.ndarray]
    classes: ClassMap
    device: str


class _FrameView:
    """One frame, read lazily: its depth, the network's class probabilities and (where an oracle folder has the
    frame) its label map are read when a route sample first needs them."""

    def __init__(self, rec: Recording, k: int, T_wc: np.ndarray, model: _Model, label_path: Path | None):
        self.rec, self.k, self.T_wc, self.model, self.label_path = rec, k, T_wc, model, label_path

    @cached_property
    def depth(self) -> np.ndarray:
        return self.rec.depth(self.k)

    @cached_property
    def prob(self) -> np.ndarray:
        m = self.model
        return class_probabilities(m.network, self.rec.color(self.k), m.size, m.device)

    @cached_property
    def label(self) -> np.ndarray | None:
        if self.label_path is None:
            return None
        return read_label(self.label_path, self.rec.shape, self.model.classes)


@dataclass
class _Pairs:
    """Route samples paired with predictions, as lists of per-(frame, wheel) arrays (concatenated at the end)."""

    trial: list[str] = field(default_factory=list)
    wheel: list[str] = field(default_factory=list)
    frame: list[np.ndarray] = field(default_factory=list)
    t: list[np.ndarray] = field(default_factory=list)
    delay: list[np.ndarray] = field(default_factory=list)
    u: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    has_oracle: list[np.ndarray] = field(default_factory=list)
    values: dict[str, list[np.ndarray]] = field(default_factory=dict)
    have_truth: bool = True

    def add(self, trial: str, wheel: str, k: int, stamps: np.ndarray, t_frame: float, cols: np.ndarray,
            rows: np.ndarray, has: np.ndarray, values: dict[str, np.ndarray]) -> None:
        n = stamps.size
        self.trial += [trial] * n
        self.wheel += [wheel] * n
        self.frame.append(np.full(n, k))
        self.t.append(stamps)
        self.delay.append(stamps - t_frame)
        self.u.append(cols)
        self.v.append(rows)
        self.has_oracle.append(has)
        for key, val in values.items():
            self.values.setdefault(key, []).append(np.asarray(val, np.float64))
        if not all(f"truth_{prop}" in values for prop in PROPERTIES):
            self.have_truth = False

    def arrays(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(where: frame, t, delay, u, v, has_oracle (n,); values (n,) by name, true values only if every pair
        has them)."""
        where = {k: np.concatenate(getattr(self, k)) for k in ("frame", "t", "delay", "u", "v", "has_oracle")}
        values = {k: np.concatenate(v) for k, v in self.values.items()
                  if self.have_truth or not k.startswith("truth_")}
        return where, values


def evaluate_routes(
    collection: Path | str,
    checkpoint: Path | str,
    properties: Path | str,
    *,
    params: RouteParams | None = None,
    trials: list[str] | None = None,
    out: Path | str | None = None,
    overwrite: bool = False,
) -> RouteReport:
    """Score predicted route properties (see module doc); writes ``out`` if given."""
    p = params if params is not None else RouteParams()
    if out is not None:
        check_overwrite(Path(out), overwrite)  # before the work, not after it
    coll = Collection.open(collection)
    classes = coll.classes
    table = load_properties(properties, classes)
    network, ckpt = load_network(checkpoint, classes, p.device)
    model = _Model(network, tuple(ckpt["size"]) if ckpt.get("size") else None,
                   table.arrays(classes, str(properties)), classes, p.device)
    counts = {"frames": 0, "frames_without_pose": 0, "trials_without_wheel_logs": 0, "trials_without_labels": 0,
              "pairs": 0, "pairs_without_oracle_label": 0}
    pairs = _Pairs()
    plots = {}
    for trial in coll.recorded_trials(trials, stage="evaluate-routes"):
        te = _usable_estimates(trial, classes, p.insitu, counts)
        if te is not None:
            plots[trial.id] = _score_trial(trial, te, model, p, pairs, counts)
    if not plots:
        raise CtemError(f"{coll.root}: no trial has both wheel logs (/wheels in recording.h5) and label maps")
    if not pairs.t:
        hint = _earliest_view(coll, list(plots), p.insitu)
        raise ParamError("lookahead", f"{p.lookahead:g} s: no route sample was seen ahead in any frame of {coll.root}"
                         + (f"; the frames first see the route {hint:.1f} s before the wheels get there: "
                            f"use a longer lookahead" if hint is not None else ""))
    where, values = pairs.arrays()
    has_oracle = where["has_oracle"].astype(bool)
    counts["pairs"] = int(where["t"].size)
    counts["pairs_without_oracle_label"] = int((~has_oracle).sum())
    report = RouteReport(
        version=1,
        generator="ctem evaluate-routes",
        collection=str(coll.root),
        trials=list(plots),
        checkpoint=str(checkpoint),
        properties=str(properties),
        lookahead_s=float(p.lookahead),
        full_scale={k: list(v) for k, v in FULL_SCALE.items()},
        definitions=DEFINITIONS,
        paper=PAPER,
        gaussian_nominal_coverage=GAUSSIAN_NOMINAL_COVERAGE,
        counts=counts,
        **_metrics(values, has_oracle, np.asarray(pairs.wheel), pairs.have_truth),
    )
    if out is not None:
        report.out = Path(out)
        _write_outputs(report.out, report, pairs, where, values, plots, overwrite)
        log.info(f"wrote {report.out}")
    return report


def _usable_estimates(trial: Trial, classes: ClassMap, config: InSituConfig, counts: dict[str, int]
                      ) -> TrialEstimates | None:
    """The trial's in-situ estimates, or None (warned and counted) without label maps or wheel logs."""
    if not any(trial.frames_in(k) for k in LABEL_SOURCES):
        counts["trials_without_labels"] += 1
        log.warning(f"{trial.dir}: no label maps (needed for the class under the wheels); trial skipped")
        return None
    te = trial_estimates(trial, classes, AUTO, config)
    if te is None:
        counts["trials_without_wheel_logs"] += 1
        log.warning(f"{trial.recording_path}: no wheel logs; trial skipped")
    return te


def _score_trial(trial: Trial, te: TrialEstimates, model: _Model, p: RouteParams, pairs: _Pairs,
                 counts: dict[str, int]) -> tuple[np.ndarray | None, dict[str, np.ndarray], dict]:
    """Pair the route samples of one trial (into ``pairs``); returns what its Fig. 14 shows: (the frame that sees
    the most of the route ahead, its route pixels per wheel, the series along the route per wheel)."""
    oracle_kind = next((k for k in ORACLE_SOURCES if trial.frames_in(k)), None)
    oracle_frames = set(trial.frames_in(oracle_kind)) if oracle_kind else set()
    # per wheel sample: the values of the latest frame that saw it (frames come in increasing order)
    latest: dict[str, dict[int, tuple[dict[str, float], bool]]] = {w: {} for w in te.samples}
    uv_of: dict[int, dict[str, np.ndarray]] = {}  # per frame: the route pixels it sees
    with Recording(trial.recording_path) as rec:
        times = frame_mocap_times(rec)
        frames = list(range(0, rec.num_frames, p.every))
        have_pose, poses = frame_poses(rec, frames)
        for j, k in enumerate(track(frames, f"routes {trial.id}")):
            counts["frames"] += 1
            if not have_pose[j]:
                counts["frames_without_pose"] += 1
                continue
            label_path = trial.frame_path(oracle_kind, k) if k in oracle_frames else None
            view = _FrameView(rec, k, poses[j], model, label_path)
            for wname, s in te.samples.items():
                seen = _seen_ahead(view, s, float(times[k]), p.lookahead)
                if seen is None:
                    continue
                idx, rows, cols = seen
                values, has = _pair_values(view, s, idx, rows, cols)
                pairs.add(trial.id, wname, k, s.stamp[idx], times[k], cols, rows, has, values)
                for n, i in enumerate(idx):
                    latest[wname][int(i)] = ({key: v[n] for key, v in values.items()}, bool(has[n]))
                uv_of.setdefault(k, {})[wname] = np.stack([cols, rows], 1).astype(float)
        best = max(uv_of, key=lambda f: sum(len(v) for v in uv_of[f].values())) if uv_of else None
        best_image = rec.color(best) if best is not None else None
    return best_image, uv_of.get(best, {}), _series(te, latest)


def _seen_ahead(view: _FrameView, s: WheelSamples, t_frame: float, lookahead: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The usable samples of one wheel within ``lookahead`` s after the frame that the frame sees: (sample
    indices, rows, cols), or None."""
    idx = np.flatnonzero(s.ok & (s.stamp > t_frame) & (s.stamp <= t_frame + lookahead))
    if idx.size == 0:
        return None
    vis, rows, cols = visible_pixels(view.rec, view.k, view.T_wc, s.position[idx], depth=view.depth)
    if not vis.any():
        return None
    return idx[vis], rows[vis], cols[vis]


def _pair_values(view: _FrameView, s: WheelSamples, idx: np.ndarray, rows: np.ndarray, cols: np.ndarray
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The values of the pairs seen at pixels (rows, cols): the network's mixture mean, std and implied
    coverage, the oracle's (the true class's Gaussian), the in-situ estimates and (synthetic data) the truth;
    and which pairs have an oracle label."""
    arrays, classes = view.model.arrays, view.model.classes
    prob = view.prob[rows, cols].astype(np.float64)
    prob /= prob.sum(-1, keepdims=True)
    values: dict[str, np.ndarray] = {}
    for prop in PROPERTIES:
        mu_c, sd_c = arrays[f"{prop}_mu"], arrays[f"{prop}_sigma"]
        mean, std = mixture(prob, mu_c, sd_c)
        values[f"{prop}_mean"] = mean
        values[f"{prop}_std"] = std
        values[f"{prop}_implied"] = mixture_coverage(prob, mu_c, sd_c, mean, std)
    label = view.label
    if label is not None:
        lab = label[rows, cols]
        has = lab != classes.ignore_index
    else:
        lab = np.zeros(idx.size, np.uint8)
        has = np.zeros(idx.size, bool)
    lab_safe = np.where(has, lab, 0)
    for prop in PROPERTIES:
        mu_c, sd_c = arrays[f"{prop}_mu"], arrays[f"{prop}_sigma"]
        values[f"oracle_{prop}_mean"] = np.where(has, mu_c[lab_safe], 0.0)
        values[f"oracle_{prop}_std"] = np.where(has, sd_c[lab_safe], 0.0)
        values[f"oracle_{prop}_implied"] = np.where(has & (sd_c[lab_safe] > 0), GAUSSIAN_NOMINAL_COVERAGE, 1.0)
    for prop in PROPERTIES:
        values[f"in_situ_{prop}"] = getattr(s, prop)[idx]
    if all(f"truth_{prop}" in s.truth for prop in PROPERTIES):
        for prop in PROPERTIES:
            values[f"truth_{prop}"] = s.truth[f"truth_{prop}"][idx]
    return values, has


def _earliest_view(coll: Collection, trial_ids: list[str], config: InSituConfig) -> float | None:
    """Smallest delay (s) with which any frame sees a usable wheel sample ahead (any lookahead), or None."""
    best = None
    for tid in trial_ids:
        trial = coll.trial(tid)
        te = trial_estimates(trial, coll.classes, AUTO, config)
        with Recording(trial.recording_path) as rec:
            times = frame_mocap_times(rec)
            frames = np.arange(0, rec.num_frames, max(1, rec.num_frames // 20))
            have, poses = frame_poses(rec, frames)
            for j, k in enumerate(frames):
                if not have[j]:
                    continue
                depth = rec.depth(k)
                for s in te.samples.values():
                    idx = np.flatnonzero(s.ok & (s.stamp > times[k]))
                    if idx.size:
                        vis, _, _ = visible_pixels(rec, k, poses[j], s.position[idx], depth=depth)
                        if vis.any():
                            d = float((s.stamp[idx][vis] - times[k]).min())
                            best = d if best is None else min(best, d)
    return best


def _series(te: TrialEstimates, latest: dict[str, dict[int, tuple[dict[str, float], bool]]]) -> dict:
    """wheel -> property -> arrays along the route (each wheel sample with its latest prediction)."""
    out = {}
    for wname, d in latest.items():
        if not d:
            continue
        idx = np.array(sorted(d))
        has = np.array([d[i][1] for i in idx])
        s = te.samples[wname]

        def column(key: str, d=d, idx=idx) -> np.ndarray:
            return np.array([d[i][0][key] for i in idx])

        out[wname] = {}
        for prop in PROPERTIES:
            ser = {"t": s.stamp[idx], "mean": column(f"{prop}_mean"), "std": column(f"{prop}_std"),
                   "in_situ": getattr(s, prop)[idx]}
            if has.all():
                ser["oracle"] = column(f"oracle_{prop}_mean")
            out[wname][prop] = ser
    return out


def _metrics(data: dict[str, np.ndarray], has_oracle: np.ndarray, wheels: np.ndarray, have_truth: bool) -> dict:
    """The scores of routes.json: network and oracle over all pairs, per wheel, and in-situ against truth."""

    def block(sel: np.ndarray, prefix: str) -> dict | None:
        if not sel.any():
            return None
        return {prop: score_route(data[f"{prefix}{prop}_mean"][sel], data[f"{prefix}{prop}_std"][sel],
                                  data[f"in_situ_{prop}"][sel], prop, data[f"{prefix}{prop}_implied"][sel]).to_dict()
                for prop in PROPERTIES}

    every = np.ones(wheels.size, bool)
    res = {"network": block(every, ""), "oracle": block(has_oracle, "oracle_")}
    res["network_on_oracle_pairs"] = block(has_oracle, "")
    res["per_wheel"] = {
        w: {"network": block(wheels == w, ""), "oracle": block((wheels == w) & has_oracle, "oracle_")}
        for w in sorted(set(wheels.tolist()))
    }
    res["in_situ_vs_truth"] = None
    if have_truth and "truth_N" in data:
        res["in_situ_vs_truth"] = {prop: _truth_error(data[f"in_situ_{prop}"], data[f"truth_{prop}"], prop)
                                   for prop in PROPERTIES}
    return res


def _truth_error(in_situ: np.ndarray, truth: np.ndarray, prop: str) -> dict:
    mae = float(np.mean(np.abs(in_situ - truth)))
    lo, hi = FULL_SCALE[prop]
    return {"samples": int(truth.size), "mean_abs_error": mae, "full_scale_error": mae / (hi - lo)}


def _write_outputs(out: Path, report: RouteReport, pairs: _Pairs, where: dict[str, np.ndarray],
                   values: dict[str, np.ndarray], plots: dict, overwrite: bool) -> None:
    """routes.json, a Fig. 14 per trial and route_samples.csv, into ``out`` as one folder."""
    with atomic_dir(out, overwrite) as tmp:
        write_json(tmp / ROUTES_FILE, report.to_json(), "routes")
        for tid, (img, uv, series) in plots.items():
            plot_route(img, uv, series, tmp / f"route_{tid}.png",
                       title=f"{tid}: predicted properties along the driven route (Fig. 14)")

        def rows():
            for i in range(where["t"].size):
                yield [pairs.trial[i], pairs.wheel[i], str(int(where["frame"][i])), f"{where['t'][i]:.4f}",
                       f"{where['delay'][i]:.4f}", str(int(where["u"][i])), str(int(where["v"][i])),
                       *(f"{values[k][i]:.6g}" for k in values)]

        write_csv(tmp / SAMPLES_FILE, [*PAIR_COLUMNS, *values], rows())


__all__ = ["ORACLE_SOURCES", "ROUTES_FILE", "SAMPLES_FILE", "RouteReport", "evaluate_routes"]
