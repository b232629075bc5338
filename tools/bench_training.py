"""Training at the machine's limit: ctem's training loop against a bare training step, at three sizes.

The bare step is what the machine can do: DABNet-Lite, its loss and Adam on one batch already on the device,
repeated (no loader, no progress, no bookkeeping). ctem's loop is :func:`ctem.seg.train.train` on the same
model, items, batch and threads, for 1 + ``--repeats`` epochs of a few steps. Each side is timed in chunks of
one epoch's steps: the loop's epochs after the first (which pays the warm-up), the bare step's chunks half
just before and half just after that loop; the best chunk of each side gives its images per second (on a
machine shared with other work, contention only ever slows a chunk down, so the best is the least disturbed).
The ratio loop / bare says what the loop loses; the loader wait is the share of the loop's step time spent
waiting for data (``loader_share`` of ``train.json``, over the timed epochs). Targets: ratio >= 0.9 and loader
wait <= 5 %.

    python tools/bench_training.py [DATASET] [--sizes 135x240,270x480,540x960] [--device cpu|cuda]
        [--threads 2] [--batch-size 8] [--workers default,0,2] [--disk] [--amp off|bf16|fp16] [--repeats 2]

Without DATASET it builds one in a temporary folder (``ctem synth`` of 3 trials x 8 frames at 540x960, then
``ctem build-splits`` on the ground truth; about half a minute on 2 cores); the train items are cycled to
fill the steps. ``--workers`` lists loader settings to compare (``default``: ctem's own choice); ``--disk``
adds, for each, a run that reads the split from disk every epoch (``memory_budget = 0``). The default run
takes about 4 minutes on a shared 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from ctem.console import set_quiet
from ctem.seg.augment import AugmentConfig
from ctem.seg.data import TrainSet, open_dataset, to_network, training_items
from ctem.seg.losses import WeightedCrossEntropy, class_weights
from ctem.seg.models import build
from ctem.seg.train import TrainConfig, autocast_context, grad_scaler, optimizer_step, train

STEPS = {135 * 240: 4, 270 * 480: 2, 540 * 960: 1}  #: steps per epoch of ctem's loop, by size (else 2)


def make_dataset(root: Path) -> Path:
    """A synthetic yard at 540x960 turned into a dataset (ground-truth labels)."""
    from ctem.splits import SplitParams, build_splits
    from ctem.synth.generate import SynthParams, synth_collection

    synth_collection(root / "coll", params=SynthParams(trials=3, frames=8, height=540, width=960, seed=1))
    build_splits(root / "coll", root / "ds", params=SplitParams(label_source="ground_truth"))
    return root / "ds"


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class BareStep:
    """Model, loss and Adam on one fixed batch on the device; ``time(n)`` -> seconds of each of n steps."""

    def __init__(self, ds, items, size, batch_size: int, device: torch.device, amp: str, seed: int = 0) -> None:
        torch.manual_seed(seed)
        k = ds.classes.num_classes
        self.device, self.amp = device, amp
        self.model = build("dabnet-lite", k).to(device).train()
        self.loss = WeightedCrossEntropy(class_weights(ds.proportions), ds.classes.ignore_index).to(device)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=1e-3, weight_decay=5e-4)
        self.scaler = grad_scaler() if amp == "fp16" else None
        tset = TrainSet(items, size, ds.classes, AugmentConfig(ignore_index=ds.classes.ignore_index), seed)
        batch = torch.utils.data.default_collate([tset[i] for i in range(batch_size)])
        self.x, self.y = to_network(batch, device)

    def step(self) -> None:
        with autocast_context(self.amp, self.device):
            loss = self.loss(self.model(self.x), self.y)
        optimizer_step(loss, self.opt, self.scaler)
        float(loss.detach())

    def time(self, n: int) -> list[float]:
        out = []
        for _ in range(n):
            _sync(self.device)
            t = time.perf_counter()
            self.step()
            _sync(self.device)
            out.append(time.perf_counter() - t)
        return out


def _parse_size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, nargs="?", default=None, help="dataset folder (default: a synthetic one)")
    ap.add_argument("--sizes", default="135x240,270x480,540x960", help="training sizes HxW, comma-separated")
    ap.add_argument("--device", default="cpu", help="cpu or cuda (or cuda:N)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads of both")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--workers", default="default", help="loader settings to compare: default (ctem's), or numbers")
    ap.add_argument("--disk", action="store_true", help="also read the split from disk every epoch (memory_budget 0)")
    ap.add_argument("--amp", default="off", choices=("off", "bf16", "fp16"), help="mixed precision (CUDA only)")
    ap.add_argument("--repeats", type=int, default=3, help="timed loop epochs, and bare chunks of as many steps")
    ap.add_argument("--verbose", action="store_true", help="show ctem's progress and messages")
    args = ap.parse_args(argv)
    sizes = [_parse_size(s) for s in args.sizes.split(",")]
    settings = [None if w.strip() == "default" else int(w) for w in args.workers.split(",")]
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print(f"--device {args.device}: CUDA is not available (torch {torch.__version__})", file=sys.stderr)
        return 1
    if args.amp != "off" and device.type != "cuda":
        print(f"--amp {args.amp} needs --device cuda (ctem trains in float32 on CPU)", file=sys.stderr)
        return 1
    set_quiet(not args.verbose)
    torch.set_num_threads(args.threads)
    console = Console(highlight=False)
    if not console.is_terminal:
        console = Console(highlight=False, width=160)

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        root = args.dataset if args.dataset is not None else make_dataset(Path(tmp))
        ds = open_dataset(root)
        base = training_items(ds.split("train"))
        made = "" if args.dataset is not None else f" (made in {time.perf_counter() - t0:.0f} s)"
        dev_name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {args.threads} threads"
        console.print(f"dataset {root}{made}: {len(base)} train images; DABNet-Lite, batch {args.batch_size}, "
                      f"{dev_name}, amp {args.amp}, torch {torch.__version__}")
        table = Table(title="training throughput: ctem's loop vs a bare step (model, loss, Adam on a batch in memory)")
        for col in ("size", "split", "workers", "bare img/s", "loop img/s", "ratio", "loader wait", "decode s",
                    "targets"):
            table.add_column(col, justify="left" if col in ("size", "split", "targets") else "right")
        for h, w in sizes:
            steps = STEPS.get(h * w, 2)
            n = steps * args.batch_size
            items = [base[i % len(base)] for i in range(max(n, args.batch_size))]
            bare = BareStep(ds, items, (h, w), args.batch_size, device, args.amp)
            bare.time(1)  # warm-up
            for workers in settings:
                for budget in ((4096.0, 0.0) if args.disk else (4096.0,)):
                    # bare chunks of an epoch's steps, half before and half after the loop; the best of each side
                    chunks = [sum(bare.time(steps)) for _ in range(args.repeats // 2)]
                    cfg = TrainConfig(model="dabnet-lite", epochs=1 + args.repeats, batch_size=args.batch_size,
                                      size=(h, w), seed=0, device=args.device, workers=workers,
                                      threads=args.threads, validate=False, memory_budget=budget, amp=args.amp)
                    result = train(ds, Path(tmp) / "run", config=cfg, items=items, overwrite=True)
                    chunks += [sum(bare.time(steps)) for _ in range(args.repeats - args.repeats // 2)]
                    loading = json.loads((Path(tmp) / "run" / "train.json").read_text())["loader"]
                    timed = result.history[1:]  # epoch 1 pays the warm-up
                    bare_ips = n / min(chunks)
                    loop_ips = max(r["images_per_second"] for r in timed)
                    wait = sum(r["data_seconds"] for r in timed) / sum(r["data_seconds"] + r["compute_seconds"]
                                                                       for r in timed)
                    ratio = loop_ips / bare_ips
                    ok = ratio >= 0.9 and wait <= 0.05
                    table.add_row(
                        f"{h}x{w}", "memory" if loading["in_memory"] else "disk",
                        f"{loading['workers']}" + (" (default)" if workers is None else ""),
                        f"{bare_ips:.2f}", f"{loop_ips:.2f}", f"{ratio:.2f}", f"{100 * wait:.1f} %",
                        f"{loading['decode_seconds']:.1f}", "met" if ok else "missed",
                    )
            del bare
    console.print(table)
    steps = ", ".join(str(STEPS.get(h * w, 2)) for h, w in sizes)
    console.print(f"bare img/s: the best of {args.repeats} chunks of an epoch's steps ({steps} steps of "
                  f"{args.batch_size} at the sizes above), half just before and half just after the loop, after a "
                  f"warm-up step; loop img/s: the best of epochs 2..{1 + args.repeats} (epoch 1 pays the warm-up); "
                  "loader wait: their share of step time spent waiting for data. Targets: ratio >= 0.9 and loader "
                  "wait <= 5 %. Best-of, because other work on a shared machine only ever slows a run down.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
