"""Benchmark of the near-duplicate search across trials: the candidate search of :mod:`ctem.splits.candidates`
(descriptor index, then the exact block SSIM on the candidates) against the exact block SSIM of all pairs.

    python tools/bench_duplicates.py [--sizes 1000,10000,100000] [--all-pairs 1000,10000] [--recall 1000,10000]

Thumbnails are yard-like: a few small frames rendered once by ``ctem synth`` (90x160), cut into random crops
(position, size, mirror), with random gain, offset and gamma, in trials of 100; a tenth of them are planted
near-duplicates: a copy of an earlier thumbnail's crop (of another trial) moved by up to a quarter pixel, with a
little noise and brightness change. Prints, per n: the pairs above the threshold that all pairs find and the
candidate search's recall of them, the candidates, the times, and the growth exponent of each method (slope of
log time against log n; the all-pairs time at sizes it is not measured at is extrapolated as n^2). The machine
is shared: figures are noisy.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from rich.console import Console
from rich.table import Table

from ctem.splits.candidates import candidate_pairs, exact_similarity
from ctem.splits.similarity import similarity_matrix, thumbnail

TRIAL_SIZE = 100
DUP_FRACTION = 0.1


def yard_frames(trials: int = 3, frames: int = 40, seed: int = 3) -> np.ndarray:
    """(trials * frames, 90, 160, 3) uint8 frames of a small synthetic yard (rendered once, ~10 s)."""
    from ctem.io.recording import Recording
    from ctem.synth.generate import SynthParams, synth_collection

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "yard"
        synth_collection(out, params=SynthParams(trials=trials, frames=frames, height=90, width=160, seed=seed,
                                                 workers=0))
        images = []
        for t in sorted((out / "trials").iterdir()):
            with Recording(t / "recording.h5") as rec:
                images += [rec.color(k) for k in range(rec.num_frames)]
    return np.stack(images)


def _render(frames: np.ndarray, p: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    """One thumbnail from crop parameters p = (frame, x0, y0, w, h, flip, gain, offset, gamma, noise)."""
    f, x0, y0, w, h, flip, gain, offset, gamma, noise = p
    src = frames[int(f)]
    # the crop as an affine map onto a 2x-thumbnail canvas (sub-pixel positions), then the usual thumbnail
    out_w, out_h = 128, 96
    sx, sy = w / out_w, h / out_h
    m = np.float32([[sx, 0, x0], [0, sy, y0]])
    crop = cv2.warpAffine(src, m, (out_w, out_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT).astype(np.float32) / 255.0
    if flip:
        crop = crop[:, ::-1]
    crop = np.clip(gain * np.power(crop, gamma) + offset, 0, 1)
    if noise > 0 and rng is not None:
        crop = np.clip(crop + rng.normal(0, noise, crop.shape).astype(np.float32), 0, 1)
    return thumbnail((crop * 255).round().astype(np.uint8)).astype(np.float32)


def yard_thumbnails(frames: np.ndarray, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n yard-like (48, 64) float32 thumbnails and their (n,) trial ids (blocks of TRIAL_SIZE); every
    1/DUP_FRACTION-th one a perturbed copy of a random earlier one of another trial."""
    rng = np.random.default_rng(seed)
    fh, fw = frames.shape[1:3]
    groups = np.arange(n) // TRIAL_SIZE
    params = np.empty((n, 10))
    thumbs = np.empty((n, 48, 64), np.float32)
    for i in range(n):
        start = int(groups[i]) * TRIAL_SIZE  # the thumbnails before it of other trials: [0, start)
        if start and rng.random() < DUP_FRACTION:
            p = params[int(rng.integers(start))].copy()
            p[1:3] += rng.uniform(-0.25, 0.25, 2)  # a quarter frame pixel
            p[6] *= rng.uniform(0.98, 1.02)
            p[7] += rng.uniform(-0.01, 0.01)
            p[9] = rng.uniform(0.0, 0.01)
        else:
            w = rng.uniform(0.5, 1.0) * fw
            h = rng.uniform(0.5, 1.0) * fh
            p = np.array([rng.integers(len(frames)), rng.uniform(0, fw - w), rng.uniform(0, fh - h), w, h,
                          rng.random() < 0.5, rng.uniform(0.7, 1.2), rng.uniform(-0.1, 0.1), rng.uniform(0.7, 1.4),
                          0.0])
        params[i] = p
        thumbs[i] = _render(frames, p, rng)
    return thumbs, groups


def all_pairs(thumbs: np.ndarray, groups: np.ndarray, threshold: float, chunk: int = 1000) -> set[tuple[int, int]]:
    """The truth: every pair (i < j) of different groups with block SSIM above ``threshold``, by the exact test
    on all pairs (chunked)."""
    found: set[tuple[int, int]] = set()
    n = len(thumbs)
    for a in range(0, n, chunk):
        for b in range(a, n, chunk):
            s = similarity_matrix(thumbs[a:a + chunk], thumbs[b:b + chunk])
            ii, jj = np.nonzero(s > threshold)
            ii, jj = ii + a, jj + b
            keep = (ii < jj) & (groups[ii] != groups[jj])
            found.update(zip(ii[keep].tolist(), jj[keep].tolist(), strict=True))
    return found


def exponent(ns: list[int], ts: list[float]) -> float:
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1000,10000,100000", help="thumbnail counts timed")
    ap.add_argument("--all-pairs", default="1000,10000", help="sizes at which all pairs are timed (and give the "
                                                              "recall)")
    ap.add_argument("--threshold", type=float, default=0.95, help="block SSIM above which a pair is a duplicate")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    exact_sizes = [int(s) for s in args.all_pairs.split(",")]
    console = Console() if sys.stdout.isatty() else Console(width=140)  # the table whole in a log file too
    t = time.perf_counter()
    frames = yard_frames()
    console.print(f"rendered {len(frames)} yard frames (90x160) in {time.perf_counter() - t:.1f} s")
    rows = []
    for n in sizes:
        t = time.perf_counter()
        thumbs, groups = yard_thumbnails(frames, n, seed=n)
        t_make = time.perf_counter() - t
        t = time.perf_counter()
        cand = candidate_pairs(thumbs, groups, threshold=args.threshold)
        t_cand = time.perf_counter() - t
        t = time.perf_counter()
        sim = exact_similarity(thumbs, cand)
        t_exact = time.perf_counter() - t
        found = {(int(i), int(j)) for i, j in cand[sim > args.threshold]}
        row = {"n": n, "make": t_make, "cand": len(cand), "t_cand": t_cand, "t_exact": t_exact,
               "t_index": t_cand + t_exact, "found": len(found)}
        if n in exact_sizes:
            t = time.perf_counter()
            truth = all_pairs(thumbs, groups, args.threshold)
            row["t_all"] = time.perf_counter() - t
            row["truth"] = len(truth)
            row["recall"] = len(found & truth) / len(truth) if truth else 1.0
            row["extra"] = len(found - truth)
        rows.append(row)
        console.print(f"n={n}: {row}")
    measured = [r for r in rows if "t_all" in r]
    per_pair = np.mean([r["t_all"] / (r["n"] * (r["n"] - 1) / 2) for r in measured]) if measured else np.nan
    table = Table(title=f"near-duplicate pairs across trials (block SSIM > {args.threshold:g}), yard-like "
                        f"thumbnails, trials of {TRIAL_SIZE}, {DUP_FRACTION:.0%} planted")
    for col in ("n", "pairs > thr (all pairs)", "recall", "candidates", "cand. / n", "index + exact (s)",
                "of which exact (s)", "all pairs (s)"):
        table.add_column(col, justify="right")
    for r in rows:
        t_all = f"{r['t_all']:.1f}" if "t_all" in r else f"~{per_pair * r['n'] * (r['n'] - 1) / 2:.0f} (extrap.)"
        table.add_row(f"{r['n']:,}", f"{r['truth']:,}" if "truth" in r else "-",
                      f"{r['recall']:.4f}" if "recall" in r else "-", f"{r['cand']:,}",
                      f"{r['cand'] / r['n']:.2f}", f"{r['t_index']:.2f}", f"{r['t_exact']:.2f}", t_all)
    console.print(table)
    ns = [r["n"] for r in rows]
    lines = [f"growth exponent (slope of log time vs log n over n = {', '.join(f'{n:,}' for n in ns)}): "
             f"candidate search + exact test {exponent(ns, [r['t_index'] for r in rows]):.2f}, "
             f"candidates {exponent(ns, [r['cand'] for r in rows]):.2f}"]
    if len(measured) >= 2:
        at = ", ".join(f"{r['n']:,}" for r in measured)
        lines.append(f"all pairs {exponent([r['n'] for r in measured], [r['t_all'] for r in measured]):.2f} "
                     f"(measured at {at}; {per_pair * 1e6:.1f} us a pair)")
    for line in lines:
        console.print(line)


if __name__ == "__main__":
    main()
