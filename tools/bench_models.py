"""Parameters, complexity and batch-1 latency of every registered segmentation model, in one run.

Each model is profiled in a fresh Python process (:func:`ctem.seg.profile.profile_in_fresh_process`): params,
ptflops GMac (the paper's "FLOPs (G)"), torch FlopCounterMode GFLOPs, and the median latency over
``--repeats`` forwards after ``--warmup``, on CPU (``--threads``) and on CUDA when present. The last column
is DABNet-Lite's latency divided by the model's (below 1: DABNet-Lite is faster), measured in the same run.
The reference columns are the counts of NOTES section 2 (public reference implementations, 6 classes).

    python tools/bench_models.py [--size 540x960] [--repeats 10] [--threads 2] [--models a,b,...]
"""

from __future__ import annotations

import argparse
import sys

from rich.console import Console
from rich.table import Table

from ctem.errors import CtemError
from ctem.seg.models import names
from ctem.seg.profile import profile_in_fresh_process

# NOTES section 2: params and GMac at 6 classes, 1x3x540x960 (ENet and ESPNetV2 at 544x960)
REFERENCE = {
    "dabnet": (753_276, 10.357),
    "dabnet-lite": (394_748, 6.907),
    "enet": (356_886, 4.09),
    "esnet": (1_658_226, 24.10),
    "lednet": (913_981, 11.42),
    "contextnet": (874_886, 1.754),
    "fast-scnn": (1_136_374, 1.737),
    "edanet": (683_622, 8.837),
    "cgnet": (492_978, 6.924),
    "espnetv2": (1_246_402, 5.64),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="540x960", help="input HxW")
    ap.add_argument("--classes", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--models", default=None, help="comma-separated subset (default: all registered)")
    ap.add_argument("--no-cuda", action="store_true", help="CPU only even when CUDA is present")
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    models = args.models.split(",") if args.models else names()
    if "dabnet-lite" not in models:
        models = ["dabnet-lite", *models]
    import torch

    devices = ("cpu", "cuda") if torch.cuda.is_available() and not args.no_cuda else ("cpu",)
    console = Console(highlight=False)
    if not console.is_terminal:
        console = Console(highlight=False, width=180)
    rows = {}
    for name in models:
        console.print(f"profiling {name} ...", style="dim")
        try:
            rows[name] = profile_in_fresh_process(
                name, args.classes, h, w, None, devices, args.warmup, args.repeats, args.threads
            )
        except CtemError as e:
            console.print(f"[red]{name}: {e}[/red]")
    lite = rows.get("dabnet-lite")
    table = Table(title=f"segmentation models at {args.classes} classes, 1x3x{h}x{w}, batch 1 "
                        f"(median of {args.repeats} after {args.warmup} warm-up; CPU {args.threads} threads)")
    for col in ("model", "params", "ref params", "GMac", "ref GMac", "torch GFLOPs"):
        table.add_column(col, justify="left" if col == "model" else "right")
    for d in devices:
        table.add_column(f"{d} ms", justify="right")
        table.add_column(f"{d} FPS", justify="right")
        table.add_column(f"Lite/model ({d})", justify="right")
    for name, r in rows.items():
        ref = REFERENCE.get(name)
        cells = [
            name,
            f"{r['params']:,}",
            f"{ref[0]:,}" if ref else "-",
            f"{r['gmac']:.3f}",
            f"{ref[1]:.3f}" if ref else "-",
            f"{r['torch_gflops']:.2f}",
        ]
        for d in devices:
            ms = r["latency"][d]["median_ms"]
            ratio = lite["latency"][d]["median_ms"] / ms if lite else float("nan")
            cells += [f"{ms:.1f}", f"{1e3 / ms:.1f}", f"{ratio:.2f}"]
        table.add_row(*cells)
    console.print(table)
    console.print("Timings on a shared, busy machine are noisy; compare ratios from one run, not across runs.")
    return 0 if len(rows) == len(models) else 1


if __name__ == "__main__":
    sys.exit(main())
