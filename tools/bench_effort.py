"""Annotation effort, end to end: how many frames a person draws for every frame of a trial to be labelled well.

    python tools/bench_effort.py [--trials 6] [--frames 200] [--size 270x480] [--seed 0] [--per-round 2]
        [--plan-coverage C] [--window W] [--max-keys K] [--flag-doubt D] [--calibrate]
        [--complete PX] [--loop-only]

On realistic-sensor yards (``synth --sensor realistic``: depth holes, pose and calibration errors; the trials'
speeds and turn rates differ, drawn by the yard), the annotator is the ground truth: a hand-drawn frame is that
frame's ``ground_truth/`` label, brought in the way a person's would be (``export-annotation`` a folder task,
the labels drawn, ``import-annotations``). A frame **meets the target** when its labels are right on at least
``--accuracy`` (99 %) of its labelled pixels and label at least ``--coverage`` (95 %) of the whole frame; a
hand-drawn frame meets it by construction. Policies, each until every frame meets the target or it cannot
improve further:

* **ctem's loop**: ``plan-keyframes`` chooses the first frames to draw, ``propagate-labels``, then rounds of
  ``review-queue`` (its flagged frames, ``--per-round`` per trial and round, in queue order), the person draws
  them, ``propagate-labels`` again, until the queue flags nothing; with ``--calibrate`` every trial first goes
  through ``ctem calibrate --store`` (each alone; on a copy of the yard, kept beside it), whose time counts in
  ctem's share and whose recordings every policy then uses;
* **every N-th frame**: N as large as still meets the target in every frame (found by trying N from large to
  small: the best a person could guess in hindsight), propagated by ctem;
* **every N-th frame, 2D**: the same frames, each other frame labelled by DIS optical flow chained from its
  nearest drawn frame (as CVAT-style interpolation would carry a mask), and that policy's own best N.

Printed per policy: hand-drawn frames per 100 frames, share of frames meeting the target, the worst frame's
accuracy and coverage, ctem's wall time; and how well the queue's flags predict the frames below target (share
of the below-target frames that were flagged, over every round). ``--plot FILE`` draws effort against mean and
worst-frame accuracy. Cost: propagation of every frame once per round or per N tried (linear in frames).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_propagation import flow_labels, linked_collection, make_yard  # noqa: E402

from ctem.io.labels import read_label  # noqa: E402
from ctem.io.layout import Collection  # noqa: E402
from ctem.io.recording import Recording  # noqa: E402
from ctem.labels.keyframes import KeyframePlanParams, plan_keyframes  # noqa: E402
from ctem.labels.propagation import PropagationParams, propagate_collection  # noqa: E402
from ctem.labels.review import ReviewParams, correct_from_ground_truth, run_review  # noqa: E402


def frame_quality(label: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(accuracy on labelled pixels, labelled share of the whole frame)."""
    on = label != 255
    n = int(np.count_nonzero(on))
    return (float(np.count_nonzero(label[on] == truth[on])) / n if n else 0.0), n / label.size


def quality(collection: Path) -> dict[tuple[str, int], tuple[float, float]]:
    """(trial, frame) -> (accuracy, coverage) of ``labels/`` against ``ground_truth/``."""
    coll = Collection.open(collection)
    out = {}
    for t in coll.trials():
        for i in t.frames_in("ground_truth"):
            out[(t.id, i)] = frame_quality(read_label(t.frame_path("labels", i)),
                                           read_label(t.frame_path("ground_truth", i)))
    return out


def meets(q: tuple[float, float], acc: float, cov: float) -> bool:
    return q[0] >= acc and q[1] >= cov


def summary(name: str, drawn: int, frames: int, q: dict, acc: float, cov: float, seconds: float | None) -> dict:
    ok = [meets(v, acc, cov) for v in q.values()]
    worst_acc = min(v[0] for v in q.values())
    worst_cov = min(v[1] for v in q.values())
    mean_acc = float(np.mean([v[0] for v in q.values()]))
    mean_cov = float(np.mean([v[1] for v in q.values()]))
    return {"policy": name, "per100": 100.0 * drawn / frames, "drawn": drawn, "meeting": float(np.mean(ok)),
            "worst_acc": worst_acc, "worst_cov": worst_cov, "mean_acc": mean_acc, "mean_cov": mean_cov,
            "seconds": seconds}


def calibrated_yard(work: Path, yard: Path) -> tuple[Path, float]:
    """A copy of ``yard`` whose trials went through ``ctem calibrate --store`` (each trial alone: every synthetic
    trial draws its own calibration error), kept in ``work`` while the yard and the calibration's code are the
    same; and the seconds the calibration took (measured when the copy was made)."""
    import hashlib

    import ctem.labels.calibrate as calibrate_package
    from ctem.labels.calibrate import run_calibrate

    root, marker = work / f"{yard.name}_calibrated", work / f"{yard.name}_calibrated.json"
    want = json.loads((work / f"{yard.name}.json").read_text())
    code = hashlib.sha256()
    for f in sorted(Path(calibrate_package.__file__).parent.glob("*.py")):
        code.update(f.name.encode() + f.read_bytes())
    kept = json.loads(marker.read_text()) if root.is_dir() and marker.is_file() else None
    if kept is not None and kept["yard"] == want and kept.get("code") == code.hexdigest():
        return root, float(kept["seconds"])
    shutil.rmtree(root, ignore_errors=True)
    shutil.copytree(yard, root, ignore=shutil.ignore_patterns("annotations", "labels", "*.json.tmp"))
    t0 = time.perf_counter()
    for t in Collection.open(root).trial_ids():
        run_calibrate(root, trials=[t], store=True, overwrite=True)
    seconds = time.perf_counter() - t0
    marker.write_text(json.dumps({"yard": want, "code": code.hexdigest(), "seconds": seconds}))
    return root, seconds


def propagate(collection: Path, workers: int, window: int, trials: list[str] | None = None,
              max_keys: int = PropagationParams().max_keys, complete: int = 0) -> float:
    t0 = time.perf_counter()
    params = PropagationParams(workers=workers, window=window, max_keys=max_keys, complete=complete)
    propagate_collection(collection, params=params, trials=trials, overwrite=True)
    return time.perf_counter() - t0


def ctem_loop(yard: Path, work: Path, per_round: int, acc: float, cov: float, workers: int,
              max_rounds: int, plan_cov: float | None = None,
              window: int = PropagationParams().window,
              max_keys: int = PropagationParams().max_keys,
              flag_doubt: float = ReviewParams().flag_doubt, complete: int = 0) -> tuple[dict, dict]:
    """ctem's loop (its first frames planned for ``plan_cov``, default the target coverage; ``window`` and
    ``max_keys`` for the plan and the propagation alike, ``complete`` propagate-labels' own); returns its summary
    and the flag statistics."""
    coll_ids = Collection.open(yard).trial_ids()
    t0 = time.perf_counter()
    plan_params = KeyframePlanParams(coverage=plan_cov or cov, window=window, max_keys=max_keys)
    plan = plan_keyframes(yard, params=plan_params, write=False)
    plan_s = time.perf_counter() - t0
    keys = {p.trial: list(p.key_frames) for p in plan.plans}
    coll = linked_collection(yard, work / "loop", {t: [] for t in coll_ids})
    for t in coll_ids:  # the first frames drawn: the plan's
        correct_from_ground_truth(coll, t, keys[t], work / "tasks" / f"{t}-plan")
    seconds = plan_s + propagate(coll, workers, window, max_keys=max_keys, complete=complete)
    below_total = flagged_below = flagged_total = 0
    pairs: list[tuple[float, bool]] = []  # (doubt, below target) of every queued frame of every round
    rounds = 0
    frames = 0
    while True:
        q = quality(coll)
        frames = len(q)
        report = run_review(coll, params=ReviewParams(coverage=cov, flag_doubt=flag_doubt), overwrite=True)
        todo: dict[str, list[int]] = {}
        for tr in report.trials:
            flagged = set(tr.flagged)  # what review-queue tells a person
            below = {i for (t, i), v in q.items() if t == tr.trial and not meets(v, acc, cov)}
            pairs += [(float(f["doubt"]), f["frame"] in below) for f in tr.queue]
            below_total += len(below)
            flagged_below += len(below & flagged)
            flagged_total += len(flagged)
            chosen = [f["frame"] for f in tr.queue if f["frame"] in flagged][:per_round]
            if chosen:
                todo[tr.trial] = chosen
        if not todo or rounds >= max_rounds:
            break
        rounds += 1
        t0 = time.perf_counter()
        for t, fr in todo.items():
            correct_from_ground_truth(coll, t, fr, work / "tasks" / f"{t}-round{rounds}")
            keys[t] = sorted(set(keys[t]) | set(fr))
        seconds += time.perf_counter() - t0 + propagate(coll, workers, window, sorted(todo), max_keys, complete)
    drawn = sum(len(v) for v in keys.values())
    planned = sum(len(p.key_frames) for p in plan.plans)
    out = summary(f"ctem loop ({planned} planned, {rounds} rounds)", drawn, frames, q, acc, cov, seconds)
    flags = {"below": below_total, "flagged_below": flagged_below, "flagged": flagged_total, "pairs": pairs}
    return out, flags


def every_nth(num_frames: int, n: int) -> list[int]:
    ks = list(range(0, num_frames, n))
    if ks[-1] != num_frames - 1:
        ks.append(num_frames - 1)
    return ks


def flow_quality(yard: Path, keys: dict[str, list[int]]) -> dict:
    """(trial, frame) -> quality of DIS flow chained from the nearest drawn frame."""
    coll = Collection.open(yard)
    out = {}
    for t in coll.trials():
        ks = keys[t.id]
        with Recording(t.recording_path) as rec:
            n = rec.num_frames
            nearest = {i: min(ks, key=lambda k: (abs(k - i), k)) for i in range(n)}
            for k in ks:
                truth_k = read_label(t.frame_path("ground_truth", k))
                out[(t.id, k)] = (1.0, 1.0)
                for side in (-1, 1):
                    targets = []
                    i = k + side
                    while 0 <= i < n and nearest[i] == k:
                        targets.append(i)
                        i += side
                    for i, lab in flow_labels(rec, k, targets, truth_k):
                        out[(t.id, i)] = frame_quality(lab, read_label(t.frame_path("ground_truth", i)))
    return out


CANDIDATES = (100, 67, 50, 40, 33, 25, 20, 15, 12, 10, 8, 6, 5, 4, 3, 2)


def best_every_nth(yard: Path, work: Path, acc: float, cov: float, workers: int, num_frames: int,
                   flow: bool, window: int = PropagationParams().window,
                   max_keys: int = PropagationParams().max_keys, complete: int = 0) -> tuple[int, dict]:
    """The largest N whose every-N-th frames meet the target in every frame (ctem's propagation, or DIS flow)."""
    ids = Collection.open(yard).trial_ids()
    best = None
    for n in CANDIDATES:
        if n >= num_frames:
            continue
        keys = {t: every_nth(num_frames, n) for t in ids}
        if flow:
            t0 = time.perf_counter()
            q = flow_quality(yard, keys)
            seconds = time.perf_counter() - t0
        else:
            coll = linked_collection(yard, work / f"every{n}", keys)
            seconds = propagate(coll, workers, window, max_keys=max_keys, complete=complete)
            q = quality(coll)
            shutil.rmtree(coll)
        s = summary(f"every {n}th{' (DIS flow)' if flow else ''}", sum(map(len, keys.values())), len(q), q, acc,
                    cov, seconds)
        best = (n, s)
        if s["meeting"] == 1.0:
            return best
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--size", default="270x480", help="HEIGHTxWIDTH (measured: with keys 12-20 frames apart, 30 "
                    "of 666 frames fell to 98.7-99.0 %% accuracy at 135x240, none below 99 %% at 270x480 even 33 "
                    "apart)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--accuracy", type=float, default=0.99)
    ap.add_argument("--coverage", type=float, default=0.95)
    ap.add_argument("--per-round", type=int, default=2, help="flagged frames drawn per trial and round")
    ap.add_argument("--max-rounds", type=int, default=12)
    ap.add_argument("--plan-coverage", type=float, help="coverage the first plan aims at (default: --coverage)")
    ap.add_argument("--loop-only", action="store_true", help="ctem's loop alone (no every-N-th search)")
    ap.add_argument("--window", type=int, default=PropagationParams().window,
                    help="propagation window of ctem's policies (planned and propagated alike; default: "
                    "propagate-labels' default)")
    ap.add_argument("--max-keys", type=int, default=PropagationParams().max_keys,
                    help="key frames fused per frame by ctem's policies (planned and propagated alike)")
    ap.add_argument("--complete", type=int, default=PropagationParams().complete,
                    help="propagate-labels --complete PX for ctem's policies (default: off)")
    ap.add_argument("--flag-doubt", type=float, default=ReviewParams().flag_doubt,
                    help="label doubt from which review-queue flags a frame (default: review-queue's)")
    ap.add_argument("--calibrate", action="store_true",
                    help="run ctem calibrate --store on every trial first (a copy of the yard); its seconds count "
                    "in ctem's share of the loop")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--work", type=Path, help="keep the yard here (reused when it matches)")
    ap.add_argument("--plot", type=Path, help="draw effort against mean and worst-frame accuracy to this PNG")
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="ctem-bench-effort-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        yard = make_yard(work, args.trials, args.frames, h, w, args.seed, "realistic")
        calibration_s = 0.0
        if args.calibrate:
            yard, calibration_s = calibrated_yard(work, yard)
        for d in ("loop", "tasks"):
            shutil.rmtree(work / d, ignore_errors=True)
        loop, flags = ctem_loop(yard, work, args.per_round, args.accuracy, args.coverage, args.workers,
                                args.max_rounds, args.plan_coverage, args.window, args.max_keys, args.flag_doubt,
                                args.complete)
        if args.calibrate:
            loop["policy"] = loop["policy"].replace("ctem loop (", "ctem loop (calibrated, ")
            loop["seconds"] += calibration_s
        rows, nth = [loop], None
        if not args.loop_only:
            n_best, nth = best_every_nth(yard, work, args.accuracy, args.coverage, args.workers, args.frames, False,
                                         args.window, args.max_keys, args.complete)
            ids = Collection.open(yard).trial_ids()
            same = {t: every_nth(args.frames, n_best) for t in ids}
            fq = flow_quality(yard, same)
            flow_same = summary(f"every {n_best}th, DIS flow", sum(map(len, same.values())), len(fq), fq,
                                args.accuracy, args.coverage, None)
            flow_best = best_every_nth(yard, work, args.accuracy, args.coverage, args.workers, args.frames, True)[1]
            rows += [nth, flow_same, flow_best]
    print(f"\n{args.trials} realistic trials x {args.frames} frames at {w}x{h}, window {args.window}, "
          f"{args.max_keys} keys per frame{f', completed {args.complete} px' if args.complete else ''}; target: "
          f"accuracy >= {args.accuracy:.0%} and whole-frame coverage >= {args.coverage:.0%} in every frame\n")
    print("| policy | drawn / 100 frames | frames meeting | worst accuracy | worst coverage | mean accuracy | "
          "ctem wall s |\n|---|---|---|---|---|---|---|")
    for r in rows:
        sec = f"{r['seconds']:.0f}" if r["seconds"] is not None and "DIS" not in r["policy"] else "-"
        print(f"| {r['policy']} | {r['per100']:.2f} | {r['meeting']:.1%} | {r['worst_acc']:.2%} | "
              f"{r['worst_cov']:.1%} | {r['mean_acc']:.2%} | {sec} |")
    share = flags["flagged_below"] / flags["below"] if flags["below"] else 1.0
    print(f"\nflags: {flags['flagged_below']} of {flags['below']} below-target frames flagged over all rounds "
          f"({share:.1%}; goal >= 90 %), {flags['flagged']} flags in all")
    doubts = np.array([d for d, _ in flags["pairs"]])
    bad = np.array([b for _, b in flags["pairs"]], bool)
    if bad.any():
        t90 = float(np.quantile(doubts[bad], 0.10))  # the doubt threshold that would flag 90 % of them
        print(f"doubt: below-target frames median {np.median(doubts[bad]):.3f}, meeting frames median "
              f"{np.median(doubts[~bad]) if (~bad).any() else float('nan'):.3f}; a threshold of {t90:.3f} would "
              f"flag 90 % of the below-target frames and {np.mean(doubts[~bad] >= t90) if (~bad).any() else 0:.1%}"
              " of the others")
    ok1 = loop["per100"] <= 3.0 and loop["meeting"] == 1.0
    print(f"goal: ctem's loop meets the target everywhere with <= 3 drawn per 100: "
          f"{'met' if ok1 else 'NOT met'} ({loop['per100']:.2f}, {loop['meeting']:.1%} meeting)")
    if nth is not None:
        ok2 = loop["per100"] <= 0.5 * nth["per100"] and loop["meeting"] == 1.0  # fewer frames, every frame right
        print(f"goal: at most half of the best every-N-th ({nth['per100']:.2f} per 100, N = {n_best}): "
              f"{'met' if ok2 else 'NOT met'} (ratio {loop['per100'] / nth['per100']:.2f})")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, key, target, what in ((axes[0], "acc", args.accuracy, "accuracy on labelled pixels (%)"),
                                      (axes[1], "cov", args.coverage, "labelled share of the whole frame (%)")):
            for r, m in zip(rows, "osD^"[:len(rows)], strict=True):
                ax.plot(r["per100"], 100 * r[f"mean_{key}"], m, label=f"{r['policy']}: mean")
                ax.plot(r["per100"], 100 * r[f"worst_{key}"], m, mfc="none", label=f"{r['policy']}: worst frame")
            ax.axhline(100 * target, color="grey", lw=0.8, ls="--")
            ax.set_xlabel("hand-drawn frames per 100 frames")
            ax.set_ylabel(what)
        axes[0].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
