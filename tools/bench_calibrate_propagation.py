"""Propagation with the calibrated extrinsic, against today's default: issue 29's goal that labels propagated with
``ctem calibrate --store``'s values and no residual alignment be at least as accurate as the default (the recorded,
biased extrinsic, with residual alignment).

A realistic-sensor yard (``ctem synth``: its planted calibration bias of 0.1-0.3 degree / 2-5 mm, its
depth-to-colour registration error and exposure skew, annotations every 20th frame) is propagated three ways, each
with and without residual alignment: with the recorded extrinsic, with each trial's ``ctem calibrate --store``
estimate, and with the true extrinsic (the ceiling of what calibration can give). Scored against the ground truth
over every target within 10 frames of a key: accuracy on labelled pixels, coverage of valid-depth pixels and of the
whole frame. The machine is shared: seconds are noisy.

    python tools/bench_calibrate_propagation.py [--trials 4] [--frames 100] [--size 540x960] [--seed 0]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from bench_calibrate import true_rig  # tools/ is this script's folder
from rich.console import Console
from rich.table import Table

from ctem.allocator import keep_freed_memory
from ctem.console import set_quiet
from ctem.io.labels import read_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.labels.calibrate import CalibrateParams, correction, run_calibrate
from ctem.labels.propagation import PropagationParams, propagate_collection
from ctem.synth.generate import synth_collection
from ctem.synth.params import SynthParams

KEY_EVERY = 20
WITHIN = 10


def score(root: Path) -> tuple[float, float, float]:
    """(accuracy %, coverage of valid-depth pixels %, coverage of the whole frame %) over the targets within
    ``WITHIN`` frames of a key, pixels with a ground-truth class only."""
    right = labelled = valid = valid_labelled = known_px = 0
    for t in Collection.open(root).recorded_trials(None, stage="bench"):
        keys = set(t.frames_in("annotations"))
        with Recording(t.recording_path) as rec:
            for i in t.frames_in("labels"):
                if i in keys or min(abs(i - k) for k in keys) > WITHIN:
                    continue
                pred, gt = read_label(t.frame_path("labels", i)), read_label(t.frame_path("ground_truth", i))
                depth = rec.depth(i) > 0
                known = gt != 255
                lab = (pred != 255) & known
                right += int(np.count_nonzero(lab & (pred == gt)))
                labelled += int(np.count_nonzero(lab))
                valid += int(np.count_nonzero(depth & known))
                valid_labelled += int(np.count_nonzero(lab & depth))
                known_px += int(np.count_nonzero(known))
    return 100.0 * right / labelled, 100.0 * valid_labelled / valid, 100.0 * labelled / known_px


def copy_yard(yard: Path, dst: Path) -> Path:
    shutil.copytree(yard, dst, ignore=shutil.ignore_patterns("labels", "confidence", "propagation.json"))
    return dst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--size", default="540x960", help="HxW")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    keep_freed_memory()  # as the ctem command's process
    set_quiet(True)
    console = Console(width=160)
    work = Path(tempfile.mkdtemp(prefix="bench_calibrate_propagation_"))
    try:
        yard = work / "yard"
        t0 = time.perf_counter()
        synth_collection(yard, params=SynthParams(args.trials, args.frames, h, w, seed=args.seed,
                                                  key_every=KEY_EVERY, workers=0))
        console.print(f"synth: {args.trials} trials x {args.frames} frames at {w}x{h}, realistic sensor, annotations "
                      f"every {KEY_EVERY}th frame, in {time.perf_counter() - t0:.0f} s")
        roots = {name: copy_yard(yard, work / name) for name in ("recorded", "calibrated", "true")}

        cal_table = Table(title="ctem calibrate --store, per trial (largest error about / along a body axis, "
                                "every direction, observable or not)")
        for col in ("trial", "recorded deg", "recorded mm", "calibrated deg", "calibrated mm", "kept at the prior",
                    "s"):
            cal_table.add_column(col, justify="right")
        for t in Collection.open(roots["calibrated"]).recorded_trials(None, stage="bench"):
            T_true = true_rig(t.recording_path)
            t1 = time.perf_counter()
            rep = run_calibrate(roots["calibrated"], params=CalibrateParams(), trials=[t.id], store=True).trials[0]
            e, e0 = correction(T_true, rep.T_body_camera), correction(T_true, rep.T_body_camera_prior)
            kept = [p["name"] for p in rep.parameters[:6] if not p["observable"]]
            cal_table.add_row(t.id, f"{np.max(np.abs(e0[:3])):.3f}", f"{np.max(np.abs(e0[3:])):.2f}",
                              f"{np.max(np.abs(e[:3])):.3f}", f"{np.max(np.abs(e[3:])):.2f}", ", ".join(kept) or "-",
                              f"{time.perf_counter() - t1:.0f}")
        for t in Collection.open(roots["true"]).recorded_trials(None, stage="bench"):
            T_true = true_rig(t.recording_path)
            with h5py.File(t.recording_path, "r+") as f:
                f["camera"].attrs["T_body_camera"] = T_true
        console.print(cal_table)

        table = Table(title=f"propagation against the ground truth, targets within {WITHIN} frames of a key")
        for col in ("extrinsic", "residual alignment", "accuracy %", "coverage of valid depth %",
                    "coverage of the frame %", "s"):
            table.add_column(col, justify="right")
        got: dict[tuple[str, bool], float] = {}
        for name in ("recorded", "calibrated", "true"):
            for residual in (True, False):
                t1 = time.perf_counter()
                propagate_collection(roots[name], params=PropagationParams(residual_align=residual), overwrite=True)
                acc, cov, frame = score(roots[name])
                got[name, residual] = acc
                table.add_row(name + (" (ctem calibrate --store)" if name == "calibrated" else ""),
                              "on (default)" if residual else "off", f"{acc:.3f}", f"{cov:.2f}", f"{frame:.2f}",
                              f"{time.perf_counter() - t1:.0f}")
        console.print(table)
        base, ours = got["recorded", True], got["calibrated", False]
        console.print(f"goal (issue 29): calibrated without residual alignment at least as accurate as the recorded "
                      f"extrinsic with it: {ours:.3f} % vs {base:.3f} % -> {'met' if ours >= base else 'NOT met'} "
                      f"({ours - base:+.3f} points; the true extrinsic without it: {got['true', False]:.3f} %)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
