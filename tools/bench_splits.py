"""Benchmark of the near-duplicate search of ``ctem validate`` / ``build-splits``: all pairs of two sets of
thumbnails by the vectorised block SSIM, against calling the pairwise similarity in a loop (the baseline,
measured in the same run) and skimage's windowed SSIM per pair (for scale). Also the per-frame cost of a
thumbnail at the paper's 540x960.

    python tools/bench_splits.py [--n 300]

The machine is shared: figures are noisy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table
from skimage.metrics import structural_similarity

from ctem.splits.similarity import similarity, similarity_matrix, thumbnail


def _time(fn, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300, help="thumbnails per set")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (args.n, 48, 64))
    b = rng.uniform(0, 1, (args.n, 48, 64))
    pairs = args.n * args.n
    sub = 2000  # pairs timed for the per-pair baselines
    ia, ib = rng.integers(0, args.n, sub), rng.integers(0, args.n, sub)

    t_mat = _time(lambda: similarity_matrix(a, b)) / pairs
    t_loop = _time(lambda: [similarity(a[i], b[j]) for i, j in zip(ia, ib, strict=True)], 1) / sub
    t_sk = _time(lambda: [structural_similarity(a[i], b[j], data_range=1.0) for i, j in zip(ia, ib, strict=True)],
                 1) / sub
    img = rng.integers(0, 256, (540, 960, 3), dtype=np.uint8)
    t_thumb = _time(lambda: [thumbnail(img) for _ in range(20)]) / 20

    paper_pairs = 1647 * (320 + 408) + 320 * 408  # cross-split pairs at the paper's split sizes
    table = Table(title=f"near-duplicate search, {args.n} x {args.n} thumbnails (48x64)")
    for col in ("method", "us / pair", "x baseline", "paper-size cross-split check (s)"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for name, t in (("pairwise block SSIM in a loop (baseline)", t_loop),
                    ("vectorised block SSIM (similarity_matrix)", t_mat),
                    ("skimage windowed SSIM per pair", t_sk)):
        table.add_row(name, f"{t * 1e6:.2f}", f"{t_loop / t:.1f}", f"{t * paper_pairs:.1f}")
    console = Console()
    console.print(table)
    console.print(f"thumbnail of a 540x960 frame: {t_thumb * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
