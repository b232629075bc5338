"""``ctem evaluate-routes``: predicted properties of the route ahead against in-situ estimates (Fig. 14).

For each frame, the wheel contact points of the path the rover actually drives in the next ``lookahead``
seconds are projected into the image (visible: inside, in front, not hidden per the frame's depth); the
predicted mixture mean and std are read there and paired with the in-situ estimate (eq. 6) made when the
wheel gets there. Metrics (definitions in :mod:`ctem.properties.routes`, written into the output):
full-scale error and interval coverage per property, for the network and, beside it, for an oracle
segmentation (the ground-truth labels: one-hot probabilities), which separates segmentation error from
the property model's error. On synthetic data the in-situ estimates are also compared with the truth.

Output folder (optional): ``routes.json`` (schema ``routes``), ``route_<trial>.png`` (Fig. 14) and
``route_samples.csv`` (every pair).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ctem.console import info, track, warn
from ctem.errors import CtemError
from ctem.io.atomic import atomic_dir, write_bytes
from ctem.io.labels import read_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import write_json
from ctem.properties.assign import LABEL_SOURCES, frame_mocap_times, frame_poses, visible_pixels
from ctem.properties.fit_collection import trial_estimates
from ctem.properties.insitu import InSituConfig
from ctem.properties.mixture import mixture, mixture_coverage
from ctem.properties.network import class_probabilities, load_network
from ctem.properties.routes import DEFINITIONS, FULL_SCALE, GAUSSIAN_NOMINAL_COVERAGE, PAPER, score_route
from ctem.properties.table import load_properties

ROUTES_FILE = "routes.json"
SAMPLES_FILE = "route_samples.csv"
ORACLE_SOURCES = ("ground_truth", "labels", "annotations")


def _empty_pairs() -> dict:
    return {k: [] for k in ("trial", "wheel", "frame", "t", "delay", "u", "v", "has_oracle")}


def evaluate_routes(
    collection: Path | str,
    checkpoint: Path | str,
    properties: Path | str,
    lookahead: float = 3.0,
    trials: list[str] | None = None,
    out: Path | str | None = None,
    every: int = 1,
    config: InSituConfig | None = None,
    device: str = "cpu",
    overwrite: bool = False,
) -> dict:
    """Score predicted route properties (see module doc); returns the ``routes.json`` object."""
    from ctem.properties.plots import plot_route

    if not lookahead > 0:
        raise CtemError(f"--lookahead must be positive seconds, got {lookahead}")
    if every < 1:
        raise CtemError(f"--every must be at least 1, got {every}")
    coll = Collection.open(collection)
    classes = coll.classes
    table = load_properties(properties, classes)
    arrays = table.arrays(classes, str(properties))
    model, ckpt = load_network(checkpoint, classes, device)
    size = tuple(ckpt["size"]) if ckpt.get("size") else None
    cols = _empty_pairs()
    vals: dict[str, list[float]] = {}
    counts = {"frames": 0, "frames_without_pose": 0, "trials_without_wheel_logs": 0, "trials_without_labels": 0,
              "pairs": 0,
              "pairs_without_oracle_label": 0}
    plots = {}
    trial_ids = []
    have_truth = True
    for trial in coll.trials(trials):
        if not any(trial.frames_in(k) for k in LABEL_SOURCES):
            counts["trials_without_labels"] += 1
            warn(f"{trial.dir}: no label maps (needed for the class under the wheels); trial skipped")
            continue
        te = trial_estimates(trial, classes, "auto", config)
        if te is None:
            counts["trials_without_wheel_logs"] += 1
            warn(f"{trial.recording_path}: no wheel logs; trial skipped")
            continue
        trial_ids.append(trial.id)
        oracle_kind = next((k for k in ORACLE_SOURCES if trial.frames_in(k)), None)
        oracle_frames = set(trial.frames_in(oracle_kind)) if oracle_kind else set()
        latest: dict[str, dict[int, tuple]] = {w: {} for w in te.samples}
        with Recording(trial.recording_path) as rec:
            times = frame_mocap_times(rec)
            frames = list(range(0, rec.num_frames, every))
            uv_of: dict[int, dict[str, np.ndarray]] = {}  # per frame: the route pixels it sees
            have_pose, poses = frame_poses(rec, frames)
            for j, k in enumerate(track(frames, f"routes {trial.id}")):
                counts["frames"] += 1
                if not have_pose[j]:
                    counts["frames_without_pose"] += 1
                    continue
                T_wc = poses[j]
                depth = prob = label = None
                for wname, s in te.samples.items():
                    idx = np.flatnonzero(s.ok & (s.stamp > times[k]) & (s.stamp <= times[k] + lookahead))
                    if idx.size == 0:
                        continue
                    if depth is None:
                        depth = rec.depth(k)
                    vis, rows, cc = visible_pixels(rec, k, T_wc, s.position[idx], depth=depth)
                    if not vis.any():
                        continue
                    idx, rows, cc = idx[vis], rows[vis], cc[vis]
                    if prob is None:
                        prob = class_probabilities(model, rec.color(k), size, device)
                        if k in oracle_frames:
                            label = read_label(trial.frame_path(oracle_kind, k), rec.shape, classes)
                    p = prob[rows, cc].astype(np.float64)
                    p /= p.sum(-1, keepdims=True)
                    rec_vals = {}
                    for prop in ("N", "phi"):
                        mu_c, sd_c = arrays[f"{prop}_mu"], arrays[f"{prop}_sigma"]
                        mean, std = mixture(p, mu_c, sd_c)
                        rec_vals[f"{prop}_mean"] = mean
                        rec_vals[f"{prop}_std"] = std
                        rec_vals[f"{prop}_implied"] = mixture_coverage(p, mu_c, sd_c, mean, std)
                    if label is not None:
                        lab = label[rows, cc]
                        has = lab != classes.ignore_index
                    else:
                        lab = np.zeros(idx.size, np.uint8)
                        has = np.zeros(idx.size, bool)
                    lab_safe = np.where(has, lab, 0)
                    for prop in ("N", "phi"):
                        mu_c, sd_c = arrays[f"{prop}_mu"], arrays[f"{prop}_sigma"]
                        rec_vals[f"oracle_{prop}_mean"] = np.where(has, mu_c[lab_safe], 0.0)
                        rec_vals[f"oracle_{prop}_std"] = np.where(has, sd_c[lab_safe], 0.0)
                        sd = sd_c[lab_safe]
                        rec_vals[f"oracle_{prop}_implied"] = np.where(has & (sd > 0), GAUSSIAN_NOMINAL_COVERAGE, 1.0)
                    rec_vals["in_situ_N"] = s.N[idx]
                    rec_vals["in_situ_phi"] = s.phi[idx]
                    if "truth_N" in s.truth and "truth_phi" in s.truth:
                        rec_vals["truth_N"] = s.truth["truth_N"][idx]
                        rec_vals["truth_phi"] = s.truth["truth_phi"][idx]
                    else:
                        have_truth = False
                    n = idx.size
                    cols["trial"] += [trial.id] * n
                    cols["wheel"] += [wname] * n
                    cols["frame"].append(np.full(n, k))
                    cols["t"].append(s.stamp[idx])
                    cols["delay"].append(s.stamp[idx] - times[k])
                    cols["u"].append(cc)
                    cols["v"].append(rows)
                    cols["has_oracle"].append(has)
                    for key, v in rec_vals.items():
                        vals.setdefault(key, []).append(np.asarray(v, np.float64))
                    for j, i in enumerate(idx):  # frames come in increasing order: the last one wins
                        latest[wname][int(i)] = tuple(rec_vals[key][j] for key in _SERIES_KEYS) + (bool(has[j]),)
                    uv_of.setdefault(k, {})[wname] = np.stack([cc, rows], 1).astype(float)
            # the picture: the frame that sees the most of the route ahead
            best = max(uv_of, key=lambda f: sum(len(v) for v in uv_of[f].values())) if uv_of else None
            best_image = rec.color(best) if best is not None else None
            best_uv = uv_of.get(best, {})
        series = _series(te, latest)
        plots[trial.id] = (best_image, best_uv, series)
    if not trial_ids:
        raise CtemError(f"{coll.root}: no trial has both wheel logs (/wheels in recording.h5) and label maps")
    if not cols["t"]:
        hint = _earliest_view(coll, trial_ids, config)
        raise CtemError(f"{coll.root}: no route sample was seen ahead in any frame within --lookahead {lookahead} s"
                        + (f"; the frames first see the route {hint:.1f} s before the wheels get there: "
                           f"use a longer --lookahead" if hint is not None else ""))
    pairs = {k: np.concatenate(v) for k, v in cols.items() if k not in ("trial", "wheel")}
    data = {k: np.concatenate(v) for k, v in vals.items()}
    wheels = np.asarray(cols["wheel"])
    counts["pairs"] = int(pairs["t"].size)
    counts["pairs_without_oracle_label"] = int((~pairs["has_oracle"].astype(bool)).sum())
    result = _metrics(data, pairs["has_oracle"].astype(bool), wheels, have_truth)
    result = {
        "version": 1,
        "generator": "ctem evaluate-routes",
        "collection": str(coll.root),
        "trials": trial_ids,
        "checkpoint": str(checkpoint),
        "properties": str(properties),
        "lookahead_s": float(lookahead),
        "full_scale": {k: list(v) for k, v in FULL_SCALE.items()},
        "definitions": DEFINITIONS,
        "paper": PAPER,
        "gaussian_nominal_coverage": GAUSSIAN_NOMINAL_COVERAGE,
        "counts": counts,
        **result,
    }
    _print(result)
    if out is not None:
        out = Path(out)
        with atomic_dir(out, overwrite) as tmp:
            write_json(tmp / ROUTES_FILE, result, "routes")
            for tid, (img, uv, series) in plots.items():
                plot_route(img, uv, series, tmp / f"route_{tid}.png",
                           title=f"{tid}: predicted properties along the driven route (Fig. 14)")
            header = ["trial", "wheel", "frame", "t", "delay", "u", "v", *data.keys()]
            lines = [",".join(header)]
            for i in range(pairs["t"].size):
                row = [cols["trial"][i], cols["wheel"][i], str(int(pairs["frame"][i])), f"{pairs['t'][i]:.4f}",
                       f"{pairs['delay'][i]:.4f}", str(int(pairs["u"][i])), str(int(pairs["v"][i]))]
                row += [f"{data[k][i]:.6g}" for k in data]
                lines.append(",".join(row))
            write_bytes(tmp / SAMPLES_FILE, ("\n".join(lines) + "\n").encode())
        info(f"wrote {out}")
    return result


def _earliest_view(coll: Collection, trial_ids: list[str], config) -> float | None:
    """Smallest delay (s) with which any frame sees a usable wheel sample ahead (any lookahead), or None."""
    best = None
    for tid in trial_ids:
        trial = coll.trial(tid)
        te = trial_estimates(trial, coll.classes, "auto", config)
        with Recording(trial.recording_path) as rec:
            times = frame_mocap_times(rec)
            frames = np.arange(0, rec.num_frames, max(1, rec.num_frames // 20))
            have, poses = frame_poses(rec, frames)
            for j, k in enumerate(frames):
                if not have[j]:
                    continue
                T_wc = poses[j]
                depth = rec.depth(k)
                for s in te.samples.values():
                    idx = np.flatnonzero(s.ok & (s.stamp > times[k]))
                    if idx.size:
                        vis, _, _ = visible_pixels(rec, k, T_wc, s.position[idx], depth=depth)
                        if vis.any():
                            d = float((s.stamp[idx][vis] - times[k]).min())
                            best = d if best is None else min(best, d)
    return best


_SERIES_KEYS = ("N_mean", "N_std", "phi_mean", "phi_std", "oracle_N_mean", "oracle_phi_mean")


def _series(te, latest) -> dict:
    """wheel -> property -> arrays along the route (each wheel sample with its latest prediction)."""
    out = {}
    for wname, d in latest.items():
        if not d:
            continue
        idx = np.array(sorted(d))
        rows = np.array([d[i][:-1] for i in idx])
        has = np.array([d[i][-1] for i in idx])
        s = te.samples[wname]
        out[wname] = {}
        for j, prop in enumerate(("N", "phi")):
            ser = {"t": s.stamp[idx], "mean": rows[:, 2 * j], "std": rows[:, 2 * j + 1],
                   "in_situ": (s.N if prop == "N" else s.phi)[idx]}
            if has.all():
                ser["oracle"] = rows[:, 4 + j]
            out[wname][prop] = ser
    return out


def _metrics(data: dict[str, np.ndarray], has_oracle: np.ndarray, wheels: np.ndarray, have_truth: bool) -> dict:
    def block(sel: np.ndarray, prefix: str) -> dict | None:
        if not sel.any():
            return None
        out = {}
        for prop in ("N", "phi"):
            out[prop] = score_route(data[f"{prefix}{prop}_mean"][sel], data[f"{prefix}{prop}_std"][sel],
                                    data[f"in_situ_{prop}"][sel], prop, data[f"{prefix}{prop}_implied"][sel]).to_dict()
        return out

    every = np.ones(wheels.size, bool)
    res = {"network": block(every, ""), "oracle": block(has_oracle, "oracle_")}
    res["network_on_oracle_pairs"] = block(has_oracle, "")
    res["per_wheel"] = {
        w: {"network": block(wheels == w, ""), "oracle": block((wheels == w) & has_oracle, "oracle_")}
        for w in sorted(set(wheels.tolist()))
    }
    if have_truth and "truth_N" in data:
        res["in_situ_vs_truth"] = {
            prop: {
                "samples": int(data[f"truth_{prop}"].size),
                "mean_abs_error": float(np.mean(np.abs(data[f"in_situ_{prop}"] - data[f"truth_{prop}"]))),
                "full_scale_error": float(np.mean(np.abs(data[f"in_situ_{prop}"] - data[f"truth_{prop}"]))
                                          / (FULL_SCALE[prop][1] - FULL_SCALE[prop][0])),
            }
            for prop in ("N", "phi")
        }
    else:
        res["in_situ_vs_truth"] = None
    return res


def _print(result: dict) -> None:
    from rich.table import Table

    from ctem.console import console, is_quiet

    if is_quiet():
        return
    t = Table(title=f"route metrics, lookahead {result['lookahead_s']} s ({result['counts']['pairs']} pairs)")
    for col in ("metric", "network", "oracle (true labels)", "paper"):
        t.add_column(col, justify="right" if col != "metric" else "left")

    def get(block, prop, key):
        return "-" if block is None else f"{block[prop][key]:.3f}"

    for prop in ("N", "phi"):
        t.add_row(f"full-scale error {prop}", get(result["network"], prop, "full_scale_error"),
                  get(result["oracle"], prop, "full_scale_error"), f"{PAPER['full_scale_error'][prop]:.3f}")
        t.add_row(f"coverage {prop}", get(result["network"], prop, "coverage"),
                  get(result["oracle"], prop, "coverage"), f"{PAPER['coverage'][prop]:.3f}")
        t.add_row(f"implied coverage {prop}", get(result["network"], prop, "implied_coverage"),
                  get(result["oracle"], prop, "implied_coverage"), "-")
    console.print(t)
    for name, text in DEFINITIONS.items():
        console.print(f"[dim]{name}: {text}[/dim]")


__all__ = ["LABEL_SOURCES", "evaluate_routes"]
