"""Benchmark of the near-duplicate search of ``ctem build-splits`` and ``ctem validate``: the candidate search of
:mod:`ctem.splits.candidates` (descriptor index proposes, exact block SSIM decides) against the exact block SSIM
of all pairs, and the end-to-end build-splits time.

    python tools/bench_splits.py [--sizes 1000,10000,100000] [--all-pairs 1000,10000] [--threshold 0.95]
                                 [--collections 4x50,8x100] [--skip-build]

Three tables:

1. **the cost of one pair**: the vectorised block SSIM (``similarity_matrix``) against calling the pairwise
   similarity in a loop (the baseline) and skimage's windowed SSIM per pair (for scale);
2. **candidate search vs all pairs** at n thumbnails: yard-like thumbnails, a few small frames rendered once by
   ``ctem synth`` (90x160), cut into random crops (position, size, mirror) with random gain, offset and gamma, in
   trials of 100; a tenth of them are planted near-duplicates: a copy of an earlier thumbnail's crop (of another
   trial) moved by up to a quarter pixel, with a little noise and brightness change (so the largest set repeats
   and perturbs the same yard frames). Per n: the pairs above the threshold that all pairs find and the candidate
   search's recall of them (where all pairs is run), the recall of the planted pairs above the threshold (at
   every n: they are known without all pairs), the candidates, the times and, at the end, the growth exponent
   of each (slope of log time against log n; the all-pairs time where it is not measured is extrapolated as
   n (n - 1) / 2 pairs at the measured cost a pair);
3. **build-splits end to end** on synthetic collections of two sizes (TRIALSxFRAMES at 90x160, ground-truth
   labels): the whole command, and the share of it spent in the cross-trial near-duplicate drop.

The machine is shared: figures are noisy.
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
from skimage.metrics import structural_similarity

from ctem.splits.candidates import candidate_pairs, exact_similarity
from ctem.splits.similarity import similarity, similarity_matrix, thumbnail

TRIAL_SIZE = 100
DUP_FRACTION = 0.1
SMALL = (90, 160)  # (H, W) of the synthetic frames


def _time(fn, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def exponent(ns, ts) -> float:
    """Slope of log t against log n."""
    return float(np.polyfit(np.log(np.asarray(ns, float)), np.log(np.asarray(ts, float)), 1)[0])


# --- 1. one pair -------------------------------------------------------------------------------------------

def pair_cost(console: Console, n: int = 300) -> float:
    """Table 1; returns the vectorised cost of a pair (s)."""
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (n, 48, 64))
    b = rng.uniform(0, 1, (n, 48, 64))
    sub = 2000  # pairs timed for the per-pair baselines
    ia, ib = rng.integers(0, n, sub), rng.integers(0, n, sub)
    t_mat = _time(lambda: similarity_matrix(a, b)) / (n * n)
    t_loop = _time(lambda: [similarity(a[i], b[j]) for i, j in zip(ia, ib, strict=True)], 1) / sub
    t_sk = _time(lambda: [structural_similarity(a[i], b[j], data_range=1.0) for i, j in zip(ia, ib, strict=True)],
                 1) / sub
    img = rng.integers(0, 256, (540, 960, 3), dtype=np.uint8)
    t_thumb = _time(lambda: [thumbnail(img) for _ in range(20)]) / 20
    table = Table(title=f"1. block SSIM of one pair of 48x64 thumbnails ({n} x {n} for the matrix)")
    for col in ("method", "us / pair", "x baseline", "all pairs of 10^5 frames (h)"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for name, t in (("pairwise block SSIM in a loop (baseline)", t_loop),
                    ("vectorised block SSIM (similarity_matrix)", t_mat),
                    ("skimage windowed SSIM per pair", t_sk)):
        table.add_row(name, f"{t * 1e6:.2f}", f"{t_loop / t:.1f}", f"{t * 1e5 * (1e5 - 1) / 2 / 3600:.1f}")
    console.print(table)
    console.print(f"thumbnail of a 540x960 frame: {t_thumb * 1e3:.2f} ms")
    return t_mat


# --- 2. candidate search against all pairs -------------------------------------------------------------------

def yard_frames(trials: int = 3, frames: int = 40, seed: int = 3) -> np.ndarray:
    """(trials * frames, 90, 160, 3) uint8 frames of a small synthetic yard (rendered once, ~10 s)."""
    from ctem.io.recording import Recording
    from ctem.synth.generate import SynthParams, synth_collection

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "yard"
        synth_collection(out, params=SynthParams(trials=trials, frames=frames, height=SMALL[0], width=SMALL[1],
                                                 seed=seed, workers=0))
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
    m = np.float32([[w / out_w, 0, x0], [0, h / out_h, y0]])
    crop = cv2.warpAffine(src, m, (out_w, out_h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT).astype(np.float32) / 255.0
    if flip:
        crop = crop[:, ::-1]
    crop = np.clip(gain * np.power(crop, gamma) + offset, 0, 1)
    if noise > 0 and rng is not None:
        crop = np.clip(crop + rng.normal(0, noise, crop.shape).astype(np.float32), 0, 1)
    return thumbnail((crop * 255).round().astype(np.uint8)).astype(np.float32)


def yard_thumbnails(frames: np.ndarray, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n yard-like (48, 64) float32 thumbnails, their (n,) trial ids (blocks of TRIAL_SIZE) and the (m, 2) planted
    pairs (original, copy): about DUP_FRACTION of them are perturbed copies of a random earlier one of another
    trial."""
    rng = np.random.default_rng(seed)
    fh, fw = frames.shape[1:3]
    groups = np.arange(n) // TRIAL_SIZE
    params = np.empty((n, 10))
    thumbs = np.empty((n, 48, 64), np.float32)
    planted = []
    for i in range(n):
        start = int(groups[i]) * TRIAL_SIZE  # the thumbnails before it of other trials: [0, start)
        if start and rng.random() < DUP_FRACTION:
            src = int(rng.integers(start))
            p = params[src].copy()
            p[1:3] += rng.uniform(-0.25, 0.25, 2)  # a quarter frame pixel
            p[6] *= rng.uniform(0.98, 1.02)
            p[7] += rng.uniform(-0.01, 0.01)
            p[9] = rng.uniform(0.0, 0.01)
            planted.append((src, i))
        else:
            w = rng.uniform(0.5, 1.0) * fw
            h = rng.uniform(0.5, 1.0) * fh
            p = np.array([rng.integers(len(frames)), rng.uniform(0, fw - w), rng.uniform(0, fh - h), w, h,
                          rng.random() < 0.5, rng.uniform(0.7, 1.2), rng.uniform(-0.1, 0.1), rng.uniform(0.7, 1.4),
                          0.0])
        params[i] = p
        thumbs[i] = _render(frames, p, rng)
    return thumbs, groups, np.asarray(planted, np.int64).reshape(-1, 2)


def all_pairs(thumbs: np.ndarray, groups: np.ndarray, threshold: float, chunk: int = 1000) -> set[tuple[int, int]]:
    """The truth: every pair (i < j) of different groups with block SSIM above ``threshold``, by the exact test
    on all pairs (chunked: memory chunk^2)."""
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


def search_vs_all_pairs(console: Console, sizes: list[int], exact_sizes: list[int], threshold: float) -> None:
    t = time.perf_counter()
    frames = yard_frames()
    console.print(f"rendered {len(frames)} yard frames ({SMALL[1]}x{SMALL[0]}) in {time.perf_counter() - t:.1f} s")
    rows = []
    for n in sizes:
        thumbs, groups, planted = yard_thumbnails(frames, n, seed=n)
        t = time.perf_counter()
        cand = candidate_pairs(thumbs, groups, threshold=threshold)
        t_cand = time.perf_counter() - t
        t = time.perf_counter()
        sim = exact_similarity(thumbs, cand)
        t_exact = time.perf_counter() - t
        found = {(int(i), int(j)) for i, j in cand[sim > threshold]}
        psim = exact_similarity(thumbs, planted[np.lexsort((planted[:, 1], planted[:, 0]))])
        above = {(int(i), int(j)) for (i, j), v in zip(planted[np.lexsort((planted[:, 1], planted[:, 0]))], psim,
                                                       strict=True) if v > threshold}
        row = {"n": n, "cand": len(cand), "t_index": t_cand + t_exact, "t_exact": t_exact, "found": len(found),
               "planted": len(above), "planted_recall": len(found & above) / len(above) if above else 1.0}
        if n in exact_sizes:
            t = time.perf_counter()
            truth = all_pairs(thumbs, groups, threshold)
            row["t_all"] = time.perf_counter() - t
            row["truth"] = len(truth)
            row["recall"] = len(found & truth) / len(truth) if truth else 1.0
            row["false"] = len(found - truth)
        rows.append(row)
        console.print(f"n={n:,}: {row['cand']:,} candidates, {row['found']:,} pairs found in {row['t_index']:.1f} s"
                      + (f", all pairs {row['t_all']:.1f} s" if "t_all" in row else ""))
    measured = [r for r in rows if "t_all" in r]
    per_pair = np.mean([r["t_all"] / (r["n"] * (r["n"] - 1) / 2) for r in measured]) if measured else np.nan
    table = Table(title=f"2. near-duplicate pairs across trials (block SSIM > {threshold:g}): candidate search vs "
                        f"all pairs; yard-like thumbnails, trials of {TRIAL_SIZE}, {DUP_FRACTION:.0%} planted")
    for col in ("n", "pairs > thr (all pairs)", "recall", "planted > thr", "planted recall", "candidates",
                "cand. / n", "search + exact (s)", "of which exact (s)", "all pairs (s)"):
        table.add_column(col, justify="right")
    for r in rows:
        t_all = f"{r['t_all']:.1f}" if "t_all" in r else f"~{per_pair * r['n'] * (r['n'] - 1) / 2:,.0f} (extrap.)"
        table.add_row(f"{r['n']:,}", f"{r['truth']:,}" if "truth" in r else "-",
                      f"{r['recall']:.4f}" if "recall" in r else "-", f"{r['planted']:,}",
                      f"{r['planted_recall']:.4f}", f"{r['cand']:,}", f"{r['cand'] / r['n']:.2f}",
                      f"{r['t_index']:.2f}", f"{r['t_exact']:.2f}", t_all)
    console.print(table)
    ns = [r["n"] for r in rows]
    console.print(f"growth exponent over n = {', '.join(f'{n:,}' for n in ns)}: candidate search + exact test "
                  f"{exponent(ns, [r['t_index'] for r in rows]):.2f} (candidates "
                  f"{exponent(ns, [r['cand'] for r in rows]):.2f})")
    if len(measured) >= 2:
        slope = exponent([r["n"] for r in measured], [r["t_all"] for r in measured])
        at = ", ".join(f"{r['n']:,}" for r in measured)
        console.print(f"growth exponent of all pairs: {slope:.2f} (measured at {at}; {per_pair * 1e6:.2f} us a pair; "
                      "2 where extrapolated)")
    if any(r.get("false") for r in rows):
        console.print("[red]pairs found that all pairs does not find: the exact test should rule them out[/red]")


# --- 3. build-splits end to end ---------------------------------------------------------------------------

def build_end_to_end(console: Console, collections: list[tuple[int, int]]) -> None:
    import ctem.splits.build as build
    from ctem.splits import SplitParams
    from ctem.synth.generate import SynthParams, synth_collection

    spent = [0.0]
    inner = build.drop_cross_trial

    def timed_drop(*args, **kwargs):
        t = time.perf_counter()
        inner(*args, **kwargs)
        spent[0] += time.perf_counter() - t

    build.drop_cross_trial = timed_drop
    rows = []
    try:
        for trials, frames in [(3, 10), *collections]:  # the first, tiny, warms up (imports, first calls)
            with tempfile.TemporaryDirectory() as tmp:
                coll = Path(tmp) / "coll"
                t = time.perf_counter()
                synth_collection(coll, params=SynthParams(trials=trials, frames=frames, height=SMALL[0],
                                                          width=SMALL[1], seed=1))
                t_synth = time.perf_counter() - t
                spent[0] = 0.0
                t = time.perf_counter()
                rep = build.build_splits(coll, Path(tmp) / "ds", params=SplitParams(label_source="ground_truth"))
                t_build = time.perf_counter() - t
                kept = sum(rep.images.values())
                rows.append((trials, frames, t_synth, t_build, spent[0], kept,
                             sum(r["dropped_cross_trial"] for r in rep.trial_rows)))
    finally:
        build.drop_cross_trial = inner
    rows = rows[1:]
    table = Table(title=f"3. build-splits end to end (synthetic yard at {SMALL[1]}x{SMALL[0]}, ground-truth labels)")
    for col in ("trials x frames", "frames", "kept", "dropped cross-trial", "build-splits (s)", "ms / frame",
                "near-duplicate drop (s)", "share"):
        table.add_column(col, justify="right")
    for trials, frames, _, t_build, t_drop, kept, cross in rows:
        n = trials * frames
        table.add_row(f"{trials} x {frames}", f"{n:,}", f"{kept:,}", f"{cross:,}", f"{t_build:.1f}",
                      f"{t_build / n * 1e3:.1f}", f"{t_drop:.2f}", f"{t_drop / t_build:.1%}")
    console.print(table)
    if len(rows) >= 2:
        ns = [r[0] * r[1] for r in rows]
        console.print(f"growth exponent of build-splits over {', '.join(f'{n:,}' for n in ns)} frames: "
                      f"{exponent(ns, [r[3] for r in rows]):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1000,10000,100000", help="thumbnail counts timed")
    ap.add_argument("--all-pairs", default="1000,10000", help="sizes at which all pairs are timed (and give the "
                                                              "recall)")
    ap.add_argument("--threshold", type=float, default=0.95, help="block SSIM above which a pair is a duplicate")
    ap.add_argument("--collections", default="4x50,8x100", help="TRIALSxFRAMES of the build-splits collections")
    ap.add_argument("--skip-build", action="store_true", help="leave out table 3")
    args = ap.parse_args()
    if not (np.isfinite(args.threshold) and 0 < args.threshold < 1):
        ap.error(f"--threshold must be in (0, 1), got {args.threshold}")
    console = Console() if sys.stdout.isatty() else Console(width=160)  # tables whole in a log file too
    pair_cost(console)
    search_vs_all_pairs(console, [int(s) for s in args.sizes.split(",")], [int(s) for s in args.all_pairs.split(",")],
                        args.threshold)
    if not args.skip_build:
        build_end_to_end(console, [tuple(int(v) for v in c.split("x")) for c in args.collections.split(",")])


if __name__ == "__main__":
    main()
