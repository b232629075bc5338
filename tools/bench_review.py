"""Does the review queue pay? Correct its top N frames per trial with ground truth, import, propagate again,
and compare mean accuracy x coverage over all frames with the same N frames chosen evenly spaced.

    python tools/bench_review.py [--trials 2] [--frames 100] [--size 135x240] [--key-every 20] [--top 5]

Also prints how well the doubt ranks what is really wrong: Spearman(doubt, true deficit) over the propagated
frames, and the mean deficit of the top 10 % frames by doubt over the mean (true deficit: share of a frame's
in-view pixels wrong or unlabelled, against ground_truth/).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from ctem.cli import main as ctem
from ctem.io.layout import Collection
from ctem.labels.review import ReviewParams, even_frames, frame_scores, review_round, run_review


def doubt_quality(collection: Path) -> tuple[float, float, int]:
    """(Spearman(doubt, deficit), mean deficit of the top 10 % by doubt / mean deficit, frames)."""
    report = run_review(collection, params=ReviewParams(), overwrite=True)
    doubt, deficit = [], []
    for t in report.trials:
        scores = frame_scores(collection, t.trial)
        for f in t.queue:
            doubt.append(f["doubt"])
            deficit.append(scores[f["frame"]]["deficit"])
    doubt, deficit = np.array(doubt), np.array(deficit)
    top = np.argsort(-doubt, kind="stable")[: max(1, int(round(0.1 * len(doubt))))]
    return float(spearmanr(doubt, deficit)[0]), float(deficit[top].mean() / deficit.mean()), len(doubt)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--size", default="135x240", help="HEIGHTxWIDTH")
    ap.add_argument("--key-every", type=int, default=20)
    ap.add_argument("--top", type=int, default=5, help="frames corrected per trial")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="ctem-bench-review-") as tmp:
        base = Path(tmp) / "yard"
        t0 = time.perf_counter()
        assert ctem(["-q", "synth", str(base), "--trials", str(args.trials), "--frames", str(args.frames),
                     "--height", str(h), "--width", str(w), "--seed", str(args.seed), "--key-every",
                     str(args.key_every)]) == 0
        assert ctem(["-q", "propagate-labels", str(base), "-j", "2"]) == 0
        print(f"yard: {args.trials} trials x {args.frames} frames at {w}x{h}, a key every {args.key_every} "
              f"({time.perf_counter() - t0:.0f} s)")
        rho, top_ratio, n = doubt_quality(base)
        print(f"doubt vs true deficit over {n} propagated frames: Spearman {rho:.3f} (goal >= 0.6); "
              f"top 10 % hold {top_ratio:.2f}x the mean deficit (goal >= 2)")
        rows = []
        for name in ("review queue", "evenly spaced"):
            col = Path(tmp) / name.replace(" ", "_")
            shutil.copytree(base, col)
            frames = None
            if name == "evenly spaced":
                c = Collection.open(col)
                frames = {t.id: even_frames(args.frames, t.frames_in("annotations"), args.top) for t in c.trials()}
            t1 = time.perf_counter()
            r = review_round(col, Path(tmp) / f"tasks_{col.name}", top=args.top, frames=frames)
            rows.append((name, r, time.perf_counter() - t1))
    print()
    print(f"{'frames chosen by':<16} {'corrected':>9} {'before':>8} {'after':>8} {'gain':>8} {'s':>5}  frames")
    for name, r, s in rows:
        picked = "; ".join(f"{t}: {' '.join(map(str, f))}" for t, f in r.corrected.items())
        total = sum(len(f) for f in r.corrected.values())
        print(f"{name:<16} {total:>9} {r.before:>8.4f} {r.after:>8.4f} {r.gain:>+8.4f} {s:>5.0f}  {picked}")
    queue, even = rows[0][1], rows[1][1]
    ratio = queue.gain / even.gain if even.gain > 0 else float("inf")
    print(f"gain ratio, review queue / evenly spaced: {ratio:.2f} (goal >= 1)")
    return 0 if queue.gain >= even.gain else 1


if __name__ == "__main__":
    sys.exit(main())
