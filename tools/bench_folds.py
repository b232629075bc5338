"""DABNet-Lite on real terrain, cross-validated by trial: every trial of a collection is the test split once.

    python tools/bench_folds.py COLLECTION --results DIR [--val sols_351_369,sols_370_378] [--epochs 10]
        [--seeds 0] [--recipe base] [--init CHECKPOINT] [--label-source annotations] [--folds T,...]
        [--table-only]

One split of seven sol groups tests on two of them, 54 tiles: its test mIoU says how the recipe does on those
sols, not on Mars terrain it has not seen. Here every trial (a group of nearby sols, data/marsscapes/manifest.csv)
is the test split of one fold (``build-splits --test-trials T --val-trials V``: V is the first trial of ``--val``
that is not T; every other trial trains), so every tile is tested exactly once, by a network that saw none of its
sols. Each fold is one ``ctem studies`` run (``run_studies``: DABNet-Lite alone, the real-terrain goals, no long
headline run) of a recipe of ``tools/bench_recipe.py`` into ``DIR/<trial>-s<seed>``; a finished fold is kept, so
an interrupted bench goes on where it stopped.

The table gives each fold's test mIoU, per-class IoU and the colour classifier's (trained on the same fold), and
two summaries: the mean of the folds (min-max), and the pooled score, the IoU of the confusion matrices summed over
the folds (every tile once; a class that a small fold lacks does not count as a zero there). ``--table-only``
prints the table from the run records alone.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_recipe import LABELS, RECIPES, recipe_of, study_params  # noqa: E402

DEFAULT_VAL = ("sols_351_369", "sols_370_378")


def folds(trials: list[str], val: tuple[str, ...]) -> list[tuple[str, str]]:
    """(test trial, val trial) per fold: each trial tests once; val is the first of ``val`` that is not the test."""
    out = []
    for t in trials:
        v = next((v for v in val if v != t and v in trials), None)
        if v is None:
            raise SystemExit(f"error: --val: no trial of {', '.join(val)} other than {t} is in the collection")
        out.append((t, v))
    return out


def run(collection: Path, results: Path, recipe: str, seeds: list[int], epochs: int, val: tuple[str, ...],
        label_source: str, init: Path | None = None, only: tuple[str, ...] = ()) -> None:
    from ctem.io.layout import Collection
    from ctem.seg.studies import run_studies
    from ctem.splits.build import SplitParams, build_splits

    trials = [t.id for t in Collection.open(collection).trials()]
    unknown = [t for t in only if t not in trials]
    if unknown:
        raise SystemExit(f"error: --folds: no trial {unknown[0]} in {collection} (has {', '.join(trials)})")
    for test, v in folds(trials, val):
        if only and test not in only:
            continue
        ds = results / "datasets" / test
        if not (ds / "splits.json").exists():
            print(f"fold {test}: dataset {ds} (val {v})", flush=True)
            build_splits(collection, ds, params=SplitParams(val_trials=(v,), test_trials=(test,),
                                                            label_source=label_source))
        for seed in seeds:
            params = study_params(recipe, seed, epochs, init)
            out = results / f"{test}-s{seed}"
            print(f"fold {test}, seed {seed}: {out}", flush=True)
            run_studies(ds, out, params=params, work=results / "work" / f"{test}-s{seed}")


def table(results: Path) -> list[str]:
    """The table's Markdown lines, from the DABNet-Lite fold records below ``results``."""
    from ctem.seg.metrics import scores

    recs = []
    classes: list[str] = []
    for path in sorted(results.glob("*-s*/runs/*.json")):
        rec = json.loads(path.read_text())
        if rec["spec"]["model"] != "dabnet-lite" or rec["miou"] is None:
            continue
        studies = json.loads((path.parents[1] / "studies.json").read_text())
        classes = studies["dataset"]["classes"]
        rec["fold"] = path.parents[1].name.rsplit("-s", 1)[0]
        rec["test_images"] = studies["dataset"]["images"]["test"]
        recs.append(rec)
    if not recs:
        return ["(no fold records below " + str(results) + ")"]
    recipes = {recipe_of(x["spec"]) or "another recipe" for x in recs}
    epochs = sorted({r["epochs"] for r in recs})
    head = (f"| test trial (DABNet-Lite, {', '.join(LABELS.get(n, n) for n in sorted(recipes))}, "
            f"{'/'.join(map(str, epochs))} epochs) | seed | test images | mIoU (%) | " + " | ".join(classes)
            + " | colour classifier mIoU (%) |")
    lines = [head, "|---" * (5 + len(classes)) + "|"]
    k = len(classes)
    total, total_colour = np.zeros((k, k)), np.zeros((k, k))
    for r in sorted(recs, key=lambda r: (r["fold"], r["seed"])):
        conf = np.asarray(r["confusion"], float)
        total += conf
        total_colour += np.asarray(r["colour"]["confusion"], float)
        cells = " | ".join("-" if v is None else f"{100 * v:.1f}" for v in r["iou"])
        lines.append(f"| {r['fold']} | {r['seed']} | {r['test_images']} | {100 * r['miou']:.1f} | {cells} | "
                     f"{100 * r['colour']['miou']:.1f} |")
    m = np.array([r["miou"] for r in recs]) * 100
    c = np.array([r["colour"]["miou"] for r in recs]) * 100
    per = np.array([[np.nan if v is None else v for v in r["iou"]] for r in recs], float) * 100
    lines.append(f"| mean of {len(recs)} folds (min-max) | | | {m.mean():.1f} ({m.min():.1f}-{m.max():.1f}) | "
                 + " | ".join(f"{v:.1f}" for v in np.nanmean(per, 0)) + f" | {c.mean():.1f} |")
    pooled, pooled_c = scores(total), scores(total_colour)
    lines.append(f"| **pooled** (confusions summed, every tile once) | | | **{100 * pooled['miou']:.1f}** | "
                 + " | ".join(f"{100 * v:.1f}" for v in pooled["iou"]) + f" | {100 * pooled_c['miou']:.1f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("collection", type=Path, nargs="?")
    ap.add_argument("--results", type=Path, required=True)
    ap.add_argument("--val", default=",".join(DEFAULT_VAL), help="val trials in order of preference")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--recipe", default="base", choices=list(RECIPES))
    ap.add_argument("--label-source", default="annotations")
    ap.add_argument("--init", type=Path, help="checkpoint the init recipe starts from")
    ap.add_argument("--folds", default="", help="only these test trials (comma-separated; e.g. one process per core)")
    ap.add_argument("--table-only", action="store_true")
    args = ap.parse_args(argv)
    if not args.table_only:
        if args.collection is None:
            print("error: a collection is needed unless --table-only", file=sys.stderr)
            return 1
        from ctem.console import set_quiet

        set_quiet(True)
        run(args.collection, args.results, args.recipe, [int(s) for s in args.seeds.split(",")], args.epochs,
            tuple(v.strip() for v in args.val.split(",") if v.strip()), args.label_source, args.init,
            tuple(t.strip() for t in args.folds.split(",") if t.strip()))
    print("\n".join(table(args.results)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
