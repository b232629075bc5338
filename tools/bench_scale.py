"""How ctem's cost grows with the collection: every stage of the pipeline at three collection sizes, each stage
run in a subprocess of its own so that its peak memory is its own.

    python tools/bench_scale.py [--sizes 3x25,3x100,12x100] [--size 72x128] [--target 1000x1000] [--workers 50]

The sizes are TRIALSxFRAMES of a synthetic yard at ``--size`` (HxW): the first two differ in frames per trial,
the last two in trials, so each stage gets two growth exponents, in frames per trial (``b_F``) and in trials
(``b_T``), each the slope of log time against log size between the two, and the exponent ``b`` of the whole
(slope of log time against log frames over the three sizes). Stages, in pipeline order, on the
same collection: synth, propagate-labels, make-partial (from the propagated labels), build-splits (propagated
labels), plan-keyframes (every trial), fit-properties (the input of predict-properties), one epoch of training
(DABNet-Lite, batch 8, no validation, the loader in process: its cost is per train sample), predict-properties
(every frame of the collection). Every stage gets this machine's cores (``ctem.compute.available_cpus``).

Printed per stage: the seconds and the cost per frame (per train sample for training) at each size, the two
exponents, the wall time extrapolated to ``--target`` (TRIALSxFRAMES, 10^3 x 10^3 by default) on this machine
two ways (linearly from the largest size's cost per frame, and as ``t * (n'/n)^max(b, 1)``), and on
``--workers`` such machines (the linear figure divided by the workers, for the stages whose work is per trial;
build-splits runs on one machine; training counts as data parallel under torchrun, not measured here), and the
peak resident memory of the stage's process tree at each size (``getrusage``: the largest of the stage's own
process and of its worker processes; the interpreter and its imports included).

The machine is shared: figures are noisy, the more so at these small sizes (fixed costs such as starting worker
processes weigh on the smallest; an exponent below 1 is such a fixed cost, not a stage getting cheaper).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

#: stage -> (what the cost is counted per, whether its work is per trial and so spreads over workers)
STAGES = {
    "synth": ("frame", True),
    "propagate-labels": ("frame", True),
    "make-partial": ("frame", True),
    "build-splits": ("frame", False),
    "plan-keyframes": ("frame", True),
    "fit-properties": ("frame", True),
    "train-epoch": ("train sample", None),
    "predict-properties": ("frame", True),
}


def _stage(stage: str, root: Path, trials: int, frames: int, size: tuple[int, int]) -> dict:
    """Run one stage on ``root`` (its collection ``root/coll``); returns what it counted."""
    from ctem.compute import available_cpus

    cpus = available_cpus()
    coll, ds = root / "coll", root / "ds"
    if stage == "synth":
        from ctem.synth.generate import SynthParams, synth_collection

        synth_collection(coll, params=SynthParams(trials=trials, frames=frames, height=size[0], width=size[1],
                                                  seed=1, workers=min(cpus, trials)))
    elif stage == "propagate-labels":
        from ctem.labels.propagation import PropagationParams, propagate_collection

        propagate_collection(coll, params=PropagationParams(workers=cpus))
    elif stage == "make-partial":
        from ctem.labels.partial import PartialParams, make_partial_collection

        make_partial_collection(coll, params=PartialParams(source="labels", seed=1))
    elif stage == "build-splits":
        from ctem.splits import SplitParams, build_splits

        build_splits(coll, ds, params=SplitParams(label_source="labels"))
    elif stage == "plan-keyframes":
        from ctem.labels.keyframes import KeyframePlanParams, plan_keyframes

        plan_keyframes(coll, params=KeyframePlanParams(workers=cpus))
    elif stage == "fit-properties":
        from ctem.properties.fit_collection import fit_properties

        fit_properties(coll, root / "props")
    elif stage == "train-epoch":
        from ctem.seg.config import TrainConfig
        from ctem.seg.train import train

        result = train(ds, root / "run", config=TrainConfig(epochs=1, batch_size=8, workers=0, threads=cpus,
                                                             validate=False))
        samples = json.loads((ds / "splits.json").read_text())["samples"]
        return {"count": sum(s["split"] == "train" for s in samples), "result": type(result).__name__}
    elif stage == "predict-properties":
        from ctem.properties.params import PredictParams
        from ctem.properties.predict import predict_properties

        predict_properties(coll, root / "run" / "checkpoint.pt", root / "props" / "properties.json",
                           root / "maps", params=PredictParams(pictures=0))
    else:
        raise ValueError(f"unknown stage {stage}")
    return {"count": trials * frames}


def worker(args: argparse.Namespace) -> None:
    """One stage in this process (called by :func:`main` in a subprocess): prints its seconds and peak RSS."""
    import os

    os.environ.setdefault("CI", "true")  # no progress bars
    from ctem.console import set_quiet

    set_quiet(True)
    size = tuple(int(v) for v in args.size.split("x"))
    t = time.perf_counter()
    out = _stage(args.stage, Path(args.root), args.trials, args.frames, size)  # type: ignore[arg-type]
    out["seconds"] = time.perf_counter() - t
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    out["rss_mb"] = max(own, kids)
    out["rss_self_mb"], out["rss_children_mb"] = own, kids
    print("RESULT " + json.dumps(out))


def _run(stage: str, root: Path, trials: int, frames: int, size: str) -> dict:
    cmd = [sys.executable, __file__, "--worker", stage, "--root", str(root), "--trials", str(trials),
           "--frames", str(frames), "--size", size]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-15:])
        raise SystemExit(f"stage {stage} at {trials}x{frames} failed (exit {proc.returncode}):\n{tail}")
    return json.loads(lines[-1][len("RESULT "):])


def _slope(t0: float, t1: float, n0: float, n1: float) -> float:
    return float(np.log(t1 / t0) / np.log(n1 / n0)) if n1 != n0 else float("nan")


def _hours(s: float) -> str:
    if s < 3600:
        return f"{s / 60:.1f} min"
    if s < 86400 * 3:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} d"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="3x25,3x100,12x100", help="three TRIALSxFRAMES: the first two share the trials, "
                                                              "the last two the frames per trial")
    ap.add_argument("--size", default="72x128", help="image HxW")
    ap.add_argument("--target", default="1000x1000", help="TRIALSxFRAMES the wall time is extrapolated to")
    ap.add_argument("--workers", type=int, default=50, help="machines of the distributed extrapolation")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--root", help=argparse.SUPPRESS)
    ap.add_argument("--trials", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--frames", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        args.stage = args.worker
        worker(args)
        return
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    if len(sizes) != 3 or sizes[0][0] != sizes[1][0] or sizes[1][1] != sizes[2][1] or sizes[1][0] >= sizes[2][0]:
        ap.error("--sizes must be three TRIALSxFRAMES: T x F1, T x F2, T2 x F2 (T2 > T)")
    if not args.workers >= 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    tt, tf = (int(v) for v in args.target.split("x"))
    console = Console() if sys.stdout.isatty() else Console(width=200)
    from ctem.compute import available_cpus

    cpus = available_cpus()
    res: dict[str, list[dict]] = {s: [] for s in STAGES}
    t_all = time.perf_counter()
    for trials, frames in sizes:
        with tempfile.TemporaryDirectory() as tmp:
            for stage in STAGES:
                r = _run(stage, Path(tmp), trials, frames, args.size)
                res[stage].append(r)
                console.print(f"{trials}x{frames} {stage}: {r['seconds']:.1f} s, {r['count']} {STAGES[stage][0]}s, "
                              f"peak RSS {r['rss_mb']:.0f} MB (own {r['rss_self_mb']:.0f}, workers "
                              f"{r['rss_children_mb']:.0f})")
    target = tt * tf
    table = Table(title=f"cost by stage, synthetic yard at {args.size.replace('x', ' x ')} px, {cpus} cores; "
                        f"extrapolated to {tt:,} trials x {tf:,} frames")
    table.add_column("stage")
    table.add_column("per")
    for t, f in sizes:
        table.add_column(f"{t}x{f}: s (ms/unit)", justify="right")
    for col in ("b_F", "b_T", "b", "1 machine, linear", "1 machine, n^max(b,1)", f"{args.workers} machines, linear"):
        table.add_column(col, justify="right")
    for t, f in sizes:
        table.add_column(f"RSS MB {t}x{f}", justify="right")
    notes = []
    for stage, (unit, spreads) in STAGES.items():
        rs = res[stage]
        secs = [r["seconds"] for r in rs]
        counts = [r["count"] for r in rs]
        b_f = _slope(secs[0], secs[1], sizes[0][1], sizes[1][1])
        b_t = _slope(secs[1], secs[2], sizes[1][0], sizes[2][0])
        share = counts[2] / (sizes[2][0] * sizes[2][1])  # train samples per frame (1 for the others)
        units = target * share
        linear = secs[2] / counts[2] * units
        b = float(np.polyfit(np.log([t * f for t, f in sizes]), np.log(secs), 1)[0])
        power = secs[2] * (target / (sizes[2][0] * sizes[2][1])) ** max(b, 1.0)  # never sublinear
        if spreads is None:
            many, mark = linear / args.workers, "*"
            notes.append(f"* {stage}: data parallel on {args.workers} machines under torchrun, assumed ideal "
                         "(not measured here)")
        elif spreads:
            many, mark = linear / args.workers, ""
        else:
            many, mark = linear, " (1 machine)"
        table.add_row(stage, unit, *(f"{s:.1f} ({s / c * 1e3:.0f})" for s, c in zip(secs, counts, strict=True)),
                      f"{b_f:.2f}", f"{b_t:.2f}", f"{b:.2f}", _hours(linear), _hours(power), _hours(many) + mark,
                      *(f"{r['rss_mb']:.0f}" for r in rs))
    console.print(table)
    for line in notes:
        console.print(line)
    rss = {s: [r["rss_mb"] for r in res[s]] for s in STAGES}
    grow = [s for s, v in rss.items() if v[2] > 1.25 * v[0] and v[2] - v[0] > 50]
    console.print("peak RSS per worker, smallest to largest collection: "
                  + ", ".join(f"{s} {v[0]:.0f} -> {v[2]:.0f} MB" for s, v in rss.items()), soft_wrap=True)
    console.print("memory grows with the collection (> 25% and > 50 MB from the smallest to the largest): "
                  + (", ".join(grow) if grow else "none"), soft_wrap=True)
    console.print(f"whole benchmark: {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
