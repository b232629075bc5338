"""Speed of the terramechanics code: the vectorised sinkage solver against a per-sample scipy ``brentq``
loop (the obvious baseline), and the estimator's throughput, measured in the same run.

    python tools/bench_terramech.py [--samples 3000] [--repeat 3]

Prints a table (median of ``repeat`` runs) with each method's time, samples per second, the ratio to the
baseline and the largest disagreement between the two solvers. Timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.optimize import brentq

from ctem.terramech import estimate_dominant, forward, solve_sinkage


def _median_time(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.samples
    N = rng.uniform(0.1, 1.6, n)
    phi = rng.uniform(20, 60, n)
    s = rng.uniform(0, 0.6, n)
    load = rng.uniform(40, 200, n)

    def loop():
        out = np.empty(n)
        for i in range(n):
            out[i] = brentq(lambda z, i=i: forward(N[i], phi[i], s[i], z)[0] - load[i], 1e-12, 0.14, xtol=1e-15)
        return out

    t_base, z_base = _median_time(loop, args.repeat)
    t_vec, z_vec = _median_time(lambda: solve_sinkage(load, N, phi, s), args.repeat)
    F, M = forward(N, phi, s, z_vec)
    t_est, _ = _median_time(lambda: estimate_dominant(F, M, s, z_vec), args.repeat)
    table = Table(title=f"terramechanics, {n} samples, median of {args.repeat} (noisy shared machine)")
    for col in ("method", "seconds", "samples/s", "speed-up vs baseline"):
        table.add_column(col, justify="right" if col != "method" else "left")
    table.add_row("sinkage: brentq per sample (baseline)", f"{t_base:.3f}", f"{n / t_base:,.0f}", "1.0")
    table.add_row("sinkage: solve_sinkage (vectorised bisection)", f"{t_vec:.3f}", f"{n / t_vec:,.0f}",
                  f"{t_base / t_vec:.1f}")
    table.add_row("estimate_dominant (eq. 6)", f"{t_est:.4f}", f"{n / t_est:,.0f}", "-")
    console = Console()
    console.print(table)
    console.print(f"largest sinkage disagreement between the solvers: {np.max(np.abs(z_vec - z_base)):.2e} m")


if __name__ == "__main__":
    main()
