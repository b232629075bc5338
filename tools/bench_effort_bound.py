"""The fewest hand-drawn frames that *any* label propagation could need, from the yard's true geometry.

    python tools/bench_effort_bound.py [--trials 6] [--frames 200] [--size 270x480] [--seed 0]
        [--coverage 0.95] [--windows 20,all] [--stride 16]

A propagated label can only be right where some drawn frame saw the same surface. On the trials of
``tools/bench_effort.py`` (the same seeds, so the same yards, paths and cameras), this renders every frame's
true depth from its true pose (no sensor error, no holes) and finds, for a sample grid of every frame (every
``--stride``-th pixel), the frames within each of ``--windows`` that see the sample's surface point: it projects into
them and agrees within 3 % (ctem's depth tolerance) with their true depth at full resolution. A frame is
covered by a set of drawn frames when at least ``--coverage`` of its samples are seen by one of them (a drawn
frame covers itself).

The least number of drawn frames that covers every frame is a set cover with partial coverage; its linear
relaxation is a **lower bound** (no integer choice can do better), computed with HiGHS. The relaxation also
lets a frame fuse every drawn frame in the window (ctem fuses the nearest two) and replaces each sample's set of
seeing frames by the interval that spans it: both only enlarge what a choice can cover, so the bound stays a
bound. Beside it, the fewest drawn frames with ctem's own fusion rule (the nearest before and after, within the
window) on the same true geometry, found by :func:`ctem.labels.keyplan.plan_pairs` (exact but for the
caution its docstring states): what a perfect sensor would let ctem's planner reach.

Cost: rendering every frame at full size (linear in frames), every pair of frames within the largest window
(frames^2 for ``all``) of ``(H/stride) x (W/stride)`` samples each, and per window a linear program whose size
grows with frames x window (frames^2 for ``all``). Measured at the defaults: 5 minutes for one trial on a quiet
2-core machine, of which the program for ``all`` took 3.6 minutes and that for 20 frames half a minute; 7-12
minutes a trial beside other work.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from ctem.io.classes import default_ctem
from ctem.labels.keyframes import VisibilityModel
from ctem.labels.keyplan import plan_pairs
from ctem.labels.propagation.warp import project_to_key, visibility
from ctem.synth.generate import make_trial

DEPTH_TOL = 0.03
"""Relative depth agreement for "sees the same surface" (ctem's default ``--depth-tol``)."""


def true_visibility(seed: int, index: int, frames: int, h: int, w: int, stride: int,
                    window: int | None = None) -> VisibilityModel:
    """Visibility of every frame's samples in every other frame at most ``window`` away (default: all) of trial
    ``index`` (true depth and poses)."""
    window = frames if window is None else min(window, frames)
    trial = make_trial(seed, index, frames, h, w, default_ctem(), 0.0, "realistic")
    cam = trial.camera
    poses = trial.path.pose(trial.times) @ trial.T_body_camera  # the colour camera's true poses
    depth = []
    for k in range(frames):
        d = trial.yard.render(cam, poses[k]).depth
        depth.append(np.where(np.isfinite(d), d, 0).astype(np.float32).ravel())
    o = stride // 2
    jj, ii = np.meshgrid(np.arange(o, w, stride, dtype=np.float32), np.arange(o, h, stride, dtype=np.float32))
    inv = np.linalg.inv(poses)
    valid = np.zeros(frames, np.int64)
    bits: dict[tuple[int, int], np.ndarray] = {}
    for t in range(frames):
        dt = depth[t].reshape(h, w)[o::stride, o::stride]
        ok = dt > 0
        z, u, v = dt[ok], jj[ok], ii[ok]
        valid[t] = len(z)
        for k in range(max(0, t - window), min(frames, t + window + 1)):
            if k != t:
                zk, idx, inside = project_to_key(z, u, v, cam, inv[k] @ poses[t])
                bits[(t, k)] = np.packbits(visibility(zk, idx, inside, depth[k], DEPTH_TOL))
    return VisibilityModel(frames, window, 2, valid, bits)


def within(model: VisibilityModel, window: int) -> VisibilityModel:
    """The same visibility, for a propagation that uses frames at most ``window`` away."""
    bits = {p: b for p, b in model.bits.items() if abs(p[0] - p[1]) <= window}
    return VisibilityModel(model.num_frames, window, model.max_keys, model.valid, bits)


def interval_groups(model: VisibilityModel, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame t's samples grouped by the interval [first, last] of frames that see them: (G, 2) int, -1 where none
    does, and (G,) counts."""
    n, win = model.num_frames, model.window
    ks = np.array([k for k in range(max(0, t - win), min(n, t + win + 1)) if k != t])
    nv = int(model.valid[t])
    if len(ks) == 0:
        return np.full((1, 2), -1), np.array([nv])
    seen = np.stack([np.unpackbits(model.bits[(t, int(k))])[:nv] for k in ks], axis=1).astype(bool)
    anyone = seen.any(1)
    first = np.where(anyone, ks[np.argmax(seen, 1)], -1)
    last = np.where(anyone, ks[len(ks) - 1 - np.argmax(seen[:, ::-1], 1)], -1)
    return np.unique(np.stack([first, last], 1), axis=0, return_counts=True)


def lower_bound(model: VisibilityModel, goal: float) -> float:
    """The linear relaxation's optimum: no set of drawn frames covering every frame has fewer members.

    Variables x_k (frame k drawn) and, per frame t and sample group g, z_tg (the group is covered), all in [0, 1]:
    minimise sum x subject to z_tg <= x_t + sum of x_k over g's interval, and sum_g n_g z_tg >= goal n_t."""
    n = model.num_frames
    rows, cols, vals, rhs = [], [], [], []
    nvar, r = n, 0  # x_0 .. x_{n-1} first, then the z of every frame's groups
    for t in range(n):
        nv = int(model.valid[t])
        if nv == 0:
            continue
        spans, counts = interval_groups(model, t)
        zs = []
        for (a, b), c in zip(spans, counts, strict=True):
            ks = sorted(set(range(a, b + 1) if a >= 0 else ()) | {t})
            rows += [r] * (1 + len(ks))
            cols += [nvar] + ks
            vals += [1.0] + [-1.0] * len(ks)
            rhs.append(0.0)
            zs.append((nvar, float(c)))
            nvar += 1
            r += 1
        for z, c in zs:
            rows.append(r)
            cols.append(z)
            vals.append(-c)
        rhs.append(-goal * nv)
        r += 1
    A = sp.csr_matrix((vals, (rows, cols)), shape=(r, nvar))
    cost = np.zeros(nvar)
    cost[:n] = 1.0
    res = linprog(cost, A_ub=A, b_ub=np.array(rhs), bounds=(0, 1), method="highs")
    if res.status != 0:
        raise RuntimeError(f"linear program: {res.message}")
    return float(res.fun)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--size", default="270x480", help="HEIGHTxWIDTH (that of tools/bench_effort.py)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--coverage", type=float, default=0.95)
    ap.add_argument("--windows", default="20,all", help="comma-separated windows (frames), 'all' = no limit")
    ap.add_argument("--stride", type=int, default=16, help="sample every N-th pixel of a frame (measured on trial "
                    "0 at window 20: stride 8 gives a bound of 8.47 frames, 16 gives 8.45)")
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    windows = [args.frames if v.strip() == "all" else int(v) for v in args.windows.split(",")]
    names = ["all" if v >= args.frames else str(v) for v in windows]
    rows = []
    for i in range(args.trials):
        t0 = time.perf_counter()
        full = true_visibility(args.seed, i, args.frames, h, w, args.stride, max(windows))  # pairs in reach
        row = {"trial": f"trial_{i:03d}", "cells": []}
        for win in windows:
            m = within(full, win)
            bound = lower_bound(m, args.coverage)
            plan = plan_pairs(m, args.coverage)
            row["cells"].append((bound, len(plan)))
        row["seconds"] = time.perf_counter() - t0
        rows.append(row)
        print(f"{row['trial']}: " + "; ".join(f"window {nm}: bound {b:.2f}, ctem's fusion {p}"
                                             for nm, (b, p) in zip(names, row["cells"], strict=True))
              + f" ({row['seconds']:.0f} s)", flush=True)
    total = args.trials * args.frames
    print(f"\n{args.trials} trials x {args.frames} frames at {w}x{h}, true geometry; a frame is covered when "
          f"{args.coverage:.0%} of its pixels are seen by a drawn frame\n")
    head = " | ".join(f"window {nm}: lower bound | window {nm}: ctem's fusion, exact" for nm in names)
    print(f"| trial | {head} |\n|---|" + "---|---|" * len(names))
    for r in rows:
        print(f"| {r['trial']} | " + " | ".join(f"{b:.2f} ({math.ceil(b - 1e-6)}) | {p}" for b, p in r["cells"])
              + " |")
    sums = [(sum(math.ceil(r["cells"][j][0] - 1e-6) for r in rows), sum(r["cells"][j][1] for r in rows))
            for j in range(len(windows))]
    print("| drawn per 100 frames | " + " | ".join(f"{100 * b / total:.2f} | {100 * p / total:.2f}" for b, p in sums)
          + " |")
    for nm, (b, _) in zip(names, sums, strict=True):
        print(f"window {nm}: no choice of drawn frames covers every frame with fewer than {100 * b / total:.2f} "
              f"per 100 (issue 34's goal: <= 3)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
