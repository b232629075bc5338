"""Evidence of real learning: DABNet-Lite trained on CPU against a per-pixel colour classifier, in test mIoU.

The colour classifier fits one Gaussian (mean and full 3x3 covariance of RGB) per class on the labelled
pixels of the train split and labels each test pixel with the class of highest posterior (Gaussian
likelihood times the class's train proportion). It sees colour only: a network that beats it by a clear
margin has learnt texture and context, not just the palette. Both are evaluated on the test split at the
labels' own resolution, in the mmsegmentation convention (:mod:`ctem.seg.metrics`).

    python tools/bench_learning.py DATASET [--size 135x240] [--epochs 10] [--threads 2] [--workers N]

Prints the budget (epochs, size, wall time), both mIoUs, per-class IoU and the margin, and the share of
training step time spent waiting for the data loader.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from ctem.io.labels import read_label, read_rgb
from ctem.seg.augment import resize_image, resize_label
from ctem.seg.colour_baseline import GaussianColourClassifier
from ctem.seg.data import EvalSet, collate_eval, loader_options, native_size, open_dataset
from ctem.seg.metrics import confusion_matrix, evaluate, scores
from ctem.seg.train import TrainConfig, train


def _row(name: str, s: dict, budget: str) -> list[str]:
    return [name, budget, f"{100 * s['miou']:.1f}", f"{100 * s['pixel_accuracy']:.1f}"] + [
        "-" if not np.isfinite(v) else f"{100 * v:.1f}" for v in s["iou"]
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--size", default="135x240", help="training/evaluation size HxW of the network (<= 270x480)")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=None,
                    help="loader processes (default: as training chooses, 0 on CPU with the split in memory)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="training output folder (default: a temporary one)")
    args = ap.parse_args(argv)
    h, w = (int(v) for v in args.size.lower().split("x"))
    torch.set_num_threads(args.threads)
    console = Console(highlight=False)
    if not console.is_terminal:
        console = Console(highlight=False, width=160)
    ds = open_dataset(args.dataset)
    k, ignore = ds.classes.num_classes, ds.classes.ignore_index
    train_s, test_s = ds.split("train"), ds.split("test")
    native = native_size(train_s[0].image)
    console.print(f"dataset {ds.root}: {len(train_s)} train / {len(test_s)} test images at {native[0]}x{native[1]}")

    # --- colour baseline: fitted at the network's training size, evaluated at the labels' size ----------
    t0 = time.perf_counter()
    pairs = []
    for s in train_s:
        img = read_rgb(s.image)
        lab = read_label(s.annotation, img.shape[:2], ds.classes)
        pairs.append((resize_image(img, h, w), resize_label(lab, h, w)))
    colour = GaussianColourClassifier(k, seed=args.seed).fit(pairs, ignore)
    cm_colour = np.zeros((k, k), np.int64)
    for s in test_s:
        img = read_rgb(s.image)
        cm_colour += confusion_matrix(colour.predict(img), read_label(s.annotation, img.shape[:2], ds.classes), k,
                                      ignore)
    colour_s = time.perf_counter() - t0

    # --- DABNet-Lite -------------------------------------------------------------------------------------
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "run"
        cfg = TrainConfig(model="dabnet-lite", epochs=args.epochs, batch_size=args.batch_size, size=(h, w),
                          seed=args.seed, workers=args.workers, threads=args.threads, validate=False)
        t0 = time.perf_counter()
        result = train(ds, out, config=cfg, overwrite=args.out is not None)
        train_s_wall = time.perf_counter() - t0
        items = [(s.image, s.annotation) for s in test_s]
        loader = torch.utils.data.DataLoader(EvalSet(items, (h, w), ds.classes), batch_size=4,
                                             collate_fn=collate_eval, **loader_options(args.workers or 0))
        cm_net, _ = evaluate(result.model, loader, k, "cpu", ignore)

    s_net, s_colour = scores(cm_net), scores(cm_colour)
    table = Table(title="test mIoU: DABNet-Lite vs per-pixel colour classifier")
    for col in ["method", "budget", "mIoU (%)", "pixel acc (%)"] + [f"IoU {n}" for n in ds.classes.names]:
        table.add_column(col, justify="left" if col in ("method", "budget") else "right")
    table.add_row(*_row("DABNet-Lite", s_net,
                        f"{args.epochs} epochs at {h}x{w}, CPU {args.threads} threads, {train_s_wall / 60:.1f} min"))
    table.add_row(*_row("colour Gaussian", s_colour, f"fit on train at {h}x{w}, {colour_s:.0f} s"))
    console.print(table)
    loader_share = np.mean([r["loader_share"] for r in result.history])
    console.print(f"margin: {100 * (s_net['miou'] - s_colour['miou']):+.1f} mIoU points; final training loss "
                  f"{result.history[-1]['loss']:.4f}; data-loader wait {100 * loader_share:.0f} % of step time "
                  f"with {result.config.workers} worker(s). Shared machine: wall times are noisy.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
