"""Clock-offset estimator on synthetic yards: error against the true offset over seeds and trial lengths.

Prints one row per (seed, frames, true offset): the estimate with mocap smoothing (ctem's default) and,
as the baseline measured in the same run, without it; error, jackknife standard error, seconds. Then the
RMS and largest error per trial length, and the baseline's ratio. The machine is shared: seconds are noisy.

    python tools/bench_clock_offset.py [--seeds 0 1 2 3] [--frames 12 48] [--offsets 0.04 0.0] [--size 135x240]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from ctem.console import set_quiet
from ctem.io.recording import Recording
from ctem.labels.clock import ClockOffsetParams, estimate_clock_offset
from ctem.synth.generate import SynthParams, synth_collection


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--frames", type=int, nargs="+", default=[12, 48])
    ap.add_argument("--offsets", type=float, nargs="+", default=[0.04, 0.0])
    ap.add_argument("--size", default="135x240")
    args = ap.parse_args()
    h, w = (int(v) for v in args.size.split("x"))
    set_quiet(True)
    table = Table(title=f"clock offset on synthetic yards ({w}x{h}, 5 Hz, search +-0.2 s)")
    for col in ("seed", "frames", "true ms", "est ms", "err ms", "+- ms", "s", "no-smooth est", "err ms", "s"):
        table.add_column(col, justify="right")
    errs: dict[int, list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for frames in args.frames:
            for offset in args.offsets:
                for seed in args.seeds:
                    root = Path(tmp) / f"y{seed}_{frames}_{offset}"
                    synth_collection(root, params=SynthParams(1, frames, h, w, seed, frames, offset))
                    with Recording(root / "trials" / "trial_000" / "recording.h5") as rec:
                        t0 = time.perf_counter()
                        e = estimate_clock_offset(rec)
                        t1 = time.perf_counter()
                        b = estimate_clock_offset(rec, params=ClockOffsetParams(smooth=False))
                        t2 = time.perf_counter()
                    err, berr = e.offset - offset, b.offset - offset
                    errs.setdefault(frames, []).append((err, berr))
                    table.add_row(str(seed), str(frames), f"{offset * 1e3:.0f}", f"{e.offset * 1e3:.1f}",
                                  f"{err * 1e3:+.1f}", f"{e.stderr * 1e3:.1f}", f"{t1 - t0:.1f}",
                                  f"{b.offset * 1e3:.1f}", f"{berr * 1e3:+.1f}", f"{t2 - t1:.1f}")
    console = Console()
    console.print(table)
    summary = Table(title="error per trial length (smoothed vs no-smooth baseline)")
    for col in ("frames", "trials", "rms ms", "max ms", "baseline rms ms", "baseline max ms", "rms ratio"):
        summary.add_column(col, justify="right")
    for frames, pairs in errs.items():
        e = np.array([p[0] for p in pairs]) * 1e3
        b = np.array([p[1] for p in pairs]) * 1e3
        rms, brms = float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean(b**2)))
        summary.add_row(str(frames), str(len(e)), f"{rms:.2f}", f"{np.abs(e).max():.2f}", f"{brms:.2f}",
                        f"{np.abs(b).max():.2f}", f"{brms / max(rms, 1e-9):.1f}x")
    console.print(summary)


if __name__ == "__main__":
    main()
