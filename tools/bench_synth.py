"""Benchmark of ``ctem synth``: frames per second end to end (yard, rendering, sensors, HDF5 and PNG writing).

Prints a table at 540x960 and 270x480: 2 worker processes (the default for big jobs on 2 cores) against
rendering in the calling process, measured in the same run. Target: >= 4 frames/s at 540x960.

    python tools/bench_synth.py [--trials 2] [--frames 40,100]

Each trial pays a fixed start (its yard, about 2 s, and a worker process's start, about 2 s), so short trials
run slower than long ones: the table gives both.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ctem.console import set_quiet
from ctem.synth.generate import SynthParams, synth_collection


def run(size: tuple[int, int], trials: int, frames: int, workers: int) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        synth_collection(Path(d) / "c", params=SynthParams(trials, frames, size[0], size[1], workers=workers))
        return trials * frames / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--frames", default="40,100", help="frames per trial, comma-separated")
    args = ap.parse_args()
    set_quiet(True)
    table = Table(title=f"ctem synth, {args.trials} trials, end to end")
    for col in ("size", "frames/trial", "worker processes", "frames/s", "x baseline (in process)", "target"):
        table.add_column(col, justify="right")
    for frames in (int(f) for f in args.frames.split(",")):
        for size in ((540, 960), (270, 480)):
            base = run(size, args.trials, frames, 0)
            par = run(size, args.trials, frames, 2)
            target = ">= 4" if size == (540, 960) else ""
            table.add_row(f"{size[1]}x{size[0]}", str(frames), "0 (in process)", f"{base:.2f}", "1.00", target)
            table.add_row(f"{size[1]}x{size[0]}", str(frames), "2", f"{par:.2f}", f"{par / base:.2f}", target)
    Console().print(table)


if __name__ == "__main__":
    main()
