"""Benchmark ``ctem make-partial``: partial masks per second at 540x960 on 2 cores (target >= 50/s).

Rows (each timed on the same synthetic frames in this run; median per mask over the frames):

* ``ours``: :func:`ctem.labels.partial.make_partial_mask` (definitive areas by one distance transform,
  shapes rasterised in their own bounding boxes), on yard-like labels with a confidence map, and on a
  harder, finely fragmented terrain (more, smaller regions: more shapes get clipped, so more are drawn).
* ``definitive step alone``: :func:`ctem.labels.partial.definitive_areas`.
* ``naive``: the same algorithm written the obvious way: a per-class exact erosion by scipy's
  Euclidean distance transform and every shape rasterised and clipped on a full-frame canvas.
* ``collection``: :func:`make_partial_collection` end to end (PNG reading and writing, partial.json).

Wall-clock and process CPU time are both printed: the machine is shared, so wall times are noisy.

Run: ``python tools/bench_partial.py [--frames N]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "2")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "2")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402
from scipy import ndimage  # noqa: E402

from ctem.compute import available_cpus  # noqa: E402
from ctem.console import set_quiet  # noqa: E402
from ctem.io.classes import ClassMap, default_ctem  # noqa: E402
from ctem.io.labels import write_label  # noqa: E402
from ctem.io.layout import Collection, Trial  # noqa: E402
from ctem.labels.partial import PartialParams, definitive_areas, make_partial_collection, make_partial_mask  # noqa: E402
from ctem.labels.partial.mask import (  # noqa: E402
    FILL_CAP,
    MAX_ATTEMPTS,
    MAX_SHAPE_FRACTION,
    MAX_SHAPES,
    MIN_SHAPE_FRACTION,
)
from ctem.labels.shapes import random_shape  # noqa: E402

H, W = 540, 960
TARGET = 50.0


# --- synthetic frames -------------------------------------------------------------------------------------
def _smooth(rng: np.random.Generator, cells: tuple[int, int], shape=(H, W)) -> np.ndarray:
    return cv2.resize(rng.standard_normal(cells).astype(np.float32), shape[::-1], interpolation=cv2.INTER_CUBIC)


def yard_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A rover-camera-like label: background above a wavy horizon, 3 ground classes in large patches,
    rocks shrinking towards the horizon, thin unknown seams at class edges; confidence lower near edges
    and in a few smooth patches."""
    f = np.stack([_smooth(rng, (3, 5)) for _ in range(3)])
    lab = f.argmax(0).astype(np.uint8)  # soil, stony soil, gravel
    lab[lab == 2] = rng.choice([2, 3])  # gravel or bedrock
    horizon = (H * (0.22 + 0.05 * _smooth(rng, (1, 6), (1, W))[0])).astype(int)
    rows = np.arange(H)[:, None]
    lab[rows < horizon[None, :]] = 5
    for _ in range(int(rng.integers(6, 20))):
        cy = int(rng.uniform(H * 0.3, H))
        scale = (cy - H * 0.25) / (H * 0.75)
        cx = int(rng.integers(0, W))
        ax = max(3, int(rng.uniform(8, 60) * scale))
        cv2.ellipse(lab, (cx, cy), (ax, max(2, int(ax * rng.uniform(0.4, 0.9)))), float(rng.uniform(-20, 20)),
                    0, 360, 4, -1)
    edges = cv2.morphologyEx(lab, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    lab[edges] = 255
    dist = cv2.distanceTransform((~edges).view(np.uint8), cv2.DIST_L2, 3)
    conf = np.clip(0.75 + 0.25 * np.minimum(dist / 12.0, 1.0) + 0.08 * _smooth(rng, (4, 7)), 0, 1)
    return lab, np.round(conf * 255).astype(np.uint8)


def fragmented_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Six classes in small regions (about 100-150 px across), unknown where two nearly tie."""
    f = np.stack([_smooth(rng, (6, 10)) for _ in range(6)])
    lab = f.argmax(0).astype(np.uint8)
    top2 = np.sort(f, axis=0)[-2:]
    lab[(top2[1] - top2[0]) < 0.03] = 255
    return lab, np.full((H, W), 255, np.uint8)


# --- the naive reference ------------------------------------------------------------------------------------
def naive_partial_mask(label, confidence, classes: ClassMap, rng, params: PartialParams) -> np.ndarray:
    """Same algorithm, the obvious way: per-class scipy EDT erosion, full-frame canvas per shape."""
    ign = classes.ignore_index
    lab = np.where(confidence.astype(np.float32) >= params.confidence_threshold * 255 - 1e-3, label, ign)
    definitive = np.full(lab.shape, ign, np.uint8)
    for c in classes.ids:
        m = np.pad(lab == c, 1, constant_values=False)
        if not m.any():
            continue
        d = ndimage.distance_transform_edt(m)[1:-1, 1:-1]
        definitive[d > params.margin] = c
    mask = np.full(lab.shape, ign, np.uint8)
    cand = np.flatnonzero(definitive != ign)
    if cand.size == 0:
        return mask
    npx = lab.size
    target = min(rng.uniform(*params.coverage) * npx, FILL_CAP * cand.size)
    a_min = MIN_SHAPE_FRACTION * npx
    a_max = min(MAX_SHAPE_FRACTION * npx, max(a_min, target))
    covered, shapes, attempts = 0, 0, 0
    while covered < target and shapes < MAX_SHAPES and attempts < MAX_ATTEMPTS:
        attempts += 1
        i = int(cand[rng.integers(cand.size)])
        if mask.flat[i] != ign:
            continue
        y, x = divmod(i, W)
        area = math.exp(rng.uniform(math.log(a_min), math.log(a_max)))
        shape = random_shape(rng, params.shapes[int(rng.integers(len(params.shapes)))], area)
        canvas = np.zeros(lab.shape, bool)
        h, w = shape.mask.shape
        y0, x0 = y - shape.anchor[0], x - shape.anchor[1]
        ty0, tx0, ty1, tx1 = max(0, y0), max(0, x0), min(H, y0 + h), min(W, x0 + w)
        canvas[ty0:ty1, tx0:tx1] = shape.mask[ty0 - y0 : ty1 - y0, tx0 - x0 : tx1 - x0]
        sub = canvas & (definitive == definitive[y, x]) & (mask == ign)
        mask[sub] = definitive[y, x]
        covered += int(sub.sum())
        shapes += 1
    return mask


# --- timing ----------------------------------------------------------------------------------------------------
def _time(fn, items) -> tuple[float, float, float]:
    """Median wall, best wall and mean CPU seconds per call of fn(item) over items (one warm-up first)."""
    fn(items[0])
    walls = []
    c0 = time.process_time()
    for it in items:
        t0 = time.perf_counter()
        fn(it)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), min(walls), (time.process_time() - c0) / len(items)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30, help="frames per row (default 30)")
    args = ap.parse_args()
    threads = available_cpus()
    cv2.setNumThreads(threads)
    set_quiet(True)
    classes = default_ctem()
    params = PartialParams()
    rng = np.random.default_rng(0)
    yard = [yard_frame(rng) for _ in range(args.frames)]
    frag = [fragmented_frame(rng) for _ in range(args.frames)]

    def ours(item):
        k, (lab, conf) = item
        return make_partial_mask(lab, conf, classes, np.random.default_rng(k), params)

    def naive(item):
        k, (lab, conf) = item
        return naive_partial_mask(lab, conf, classes, np.random.default_rng(k), params)

    def definitive(item):
        _, (lab, conf) = item
        return definitive_areas(lab, classes, params.margin, conf, params.confidence_threshold, params.min_margin)

    y_items, f_items = list(enumerate(yard)), list(enumerate(frag))
    n_naive = max(3, args.frames // 5)
    rows = [
        ("ours, yard-like labels + confidence", *_time(ours, y_items)),
        ("ours, fragmented terrain", *_time(ours, f_items)),
        ("definitive step alone (yard)", *_time(definitive, y_items)),
        ("naive: scipy EDT per class + full-frame canvas per shape (yard)", *_time(naive, y_items[:n_naive])),
        ("naive (fragmented)", *_time(naive, f_items[:n_naive])),
    ]
    shapes = [len(ours(it)[1]["shapes"]) for it in y_items]
    shapes_f = [len(ours(it)[1]["shapes"]) for it in f_items]
    cov = [ours(it)[1]["coverage"] for it in y_items]

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "bench"
        root.mkdir()
        classes.save(root / "classes.json")
        t = Trial(Collection(root), "t01")
        for i, (lab, conf) in enumerate(yard):
            write_label(t.frame_path("labels", i), lab)
            write_label(t.frame_path("confidence", i), conf)
        t0, c0 = time.perf_counter(), time.process_time()
        make_partial_collection(root, params=PartialParams(source="labels"))
        wall, cpu = (time.perf_counter() - t0) / len(yard), (time.process_time() - c0) / len(yard)
    rows.append(("collection end to end (PNG io + partial.json, yard; mean)", wall, float("nan"), cpu))

    ours_wall = rows[0][1]
    table = Table(title=f"make-partial at {H}x{W}, {args.frames} frames, cv2 threads {threads} (shared machine: noisy)")
    for col in ("what", "ms/mask (median wall)", "best wall", "masks/s (median wall)", "ms/mask (CPU)",
                "masks/s (CPU)", "time vs ours"):
        table.add_column(col, justify="left" if col == "what" else "right")
    for name, wall, best, cpu in rows:
        table.add_row(name, f"{1e3 * wall:.1f}", "-" if math.isnan(best) else f"{1e3 * best:.1f}", f"{1 / wall:.0f}",
                      f"{1e3 * cpu:.1f}", f"{1 / cpu:.0f}", f"{wall / ours_wall:.2f}")
    out = Console(width=150)
    out.print(table)
    naive_wall = rows[3][1]
    out.print(f"ours is {naive_wall / ours_wall:.1f}x faster than the naive reference on yard-like frames; "
              f"shapes per frame: yard median {statistics.median(shapes):.0f}, fragmented "
              f"{statistics.median(shapes_f):.0f}; yard coverage mean {100 * np.mean(cov):.1f} %")
    rate, cpu_rate = 1 / ours_wall, 1 / rows[0][3]
    out.print(f"target >= {TARGET:.0f} masks/s (yard-like): {'met' if rate >= TARGET else 'NOT met'} by median wall "
              f"({rate:.0f}/s), {'met' if cpu_rate >= TARGET else 'NOT met'} by CPU time ({cpu_rate:.0f}/s, one core); "
              f"load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
