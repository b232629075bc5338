"""The training recipe on real terrain, one change at a time: DABNet-Lite on a MarsScapes dataset (or any
build-splits dataset) with the base recipe and with each single change, every recipe with several seeds, at the
same number of epochs; a table of the mean test mIoU, its spread and the per-class IoU.

    python tools/bench_recipe.py DATASET --results DIR [--epochs 10] [--seeds 0,1,2]
        [--recipes base,no-augment,paper-weights,384,crop,init] [--init CHECKPOINT] [--table-only]

Each (recipe, seed) is one ``ctem studies`` run (``run_studies``: Table V of DABNet-Lite alone, the real-terrain
goals, no long headline run) into ``DIR/<recipe>-s<seed>``; a finished one is kept, so an interrupted bench goes
on where it stopped. The base recipe is the one the MarsScapes section of docs/training-and-studies.md reached
its best figure with: 256x256, class weights with c = 10 (``--class-weight-c``), augmentation on. ``--table-only``
prints the table from whatever ``DIR`` holds (any folder of run records below it, grouped by their recipe).

The budget is epochs, not minutes (every run the same work whatever the machine's load). The spread between
seeds is printed beside every mean: a change is worth something only where it moves the mean by more than that.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

RECIPES: dict[str, dict] = {
    "base": {"size": (256, 256), "class_weight_c": 10.0, "augment": True},
    "no-augment": {"size": (256, 256), "class_weight_c": 10.0, "augment": False},
    "paper-weights": {"size": (256, 256), "class_weight_c": 1.1, "augment": True},
    "384": {"size": (384, 384), "class_weight_c": 10.0, "augment": True},
    "crop": {"size": (512, 512), "crop": (256, 256), "class_weight_c": 10.0, "augment": True},
    # the base, started from the weights of --init (e.g. DABNet-Lite trained on the yard), classes matched by name
    "init": {"size": (256, 256), "class_weight_c": 10.0, "augment": True, "init": True},
}
LABELS = {"base": "256x256, c = 10, augmentation (the base)", "no-augment": "no augmentation",
          "paper-weights": "c = 1.1 (the paper's class weights)", "384": "384x384 input",
          "crop": "512x512 (the tiles' own scale), 256x256 random crops",
          "init": "the base, started from --init's weights"}


def settings(name: str, init: Path | None) -> dict:
    """The StudiesParams fields of recipe ``name`` (``init``: the checkpoint of the init recipe)."""
    r = dict(RECIPES[name])
    if r.pop("init", False):
        if init is None:
            raise SystemExit(f"error: --init: recipe {name} needs a checkpoint (checkpoint.pt of ctem train)")
        r["init"] = str(init)
    return r


def study_params(name: str, seed: int, epochs: int, init: Path | None = None):
    """The ``ctem studies`` parameters of one run of recipe ``name``: DABNet-Lite alone, Table V, the real-terrain
    goals, no long headline run, ``epochs`` epochs whatever the time."""
    from ctem.seg.studies import StudiesParams

    return StudiesParams(goals="marsscapes", budget_minutes=1000.0, headline_share=0.0, max_epochs=epochs,
                         models=("dabnet-lite",), studies=("table5",), ratios=(), seeds=(seed,), peer=None,
                         **settings(name, init))


def run(dataset: Path, results: Path, recipes: list[str], seeds: list[int], epochs: int,
        init: Path | None = None) -> None:
    from ctem.seg.studies import run_studies

    for name in recipes:
        for seed in seeds:
            params = study_params(name, seed, epochs, init)
            out = results / f"{name}-s{seed}"
            print(f"{name}, seed {seed}: {out}", flush=True)
            run_studies(dataset, out, params=params, work=results / "work" / f"{name}-s{seed}")


def recipe_of(spec: dict) -> str | None:
    """The recipe a run record's spec was trained with (None: none of RECIPES)."""
    for name, r in RECIPES.items():
        crop = tuple(spec["crop"]) if spec.get("crop") else None
        if (tuple(spec["size"]) == r["size"] and spec["augment"] == r["augment"] and crop == r.get("crop")
                and float(spec.get("class_weight_c", 1.1)) == r["class_weight_c"]
                and bool(spec.get("init")) == bool(r.get("init"))):
            return name
    return None


def table(results: Path, classes: list[str] | None = None) -> list[str]:
    """The table's Markdown lines, from every DABNet-Lite run record below ``results``."""
    by: dict[str, list[dict]] = {}
    epochs = set()
    for path in sorted(results.glob("**/runs/*.json")):
        rec = json.loads(path.read_text())
        name = recipe_of(rec["spec"])
        if rec["spec"]["model"] != "dabnet-lite" or name is None or rec["miou"] is None:
            continue
        by.setdefault(name, []).append(rec)
        epochs.add(rec["epochs"])
        if classes is None:
            classes = json.loads((path.parents[1] / "studies.json").read_text())["dataset"]["classes"]
    classes = classes or []
    lines = [f"| recipe (DABNet-Lite, {'/'.join(map(str, sorted(epochs)))} epochs) | test mIoU (%) by seed | mean "
             "(min-max) | " + " | ".join(classes) + " | colour classifier |",
             "|---" * (4 + len(classes)) + "|"]
    for name in RECIPES:
        recs = sorted(by.get(name, []), key=lambda r: r["seed"])
        if not recs:
            continue
        m = np.array([r["miou"] for r in recs]) * 100
        iou = np.array([[np.nan if v is None else v for v in r["iou"]] for r in recs], float) * 100
        spread = f"{m.mean():.1f} ({m.min():.1f}-{m.max():.1f})" if len(m) > 1 else f"{m.mean():.1f}"
        colour = np.mean([r["colour"]["miou"] for r in recs]) * 100
        by_seed = ", ".join(f"{r['seed']}: {100 * r['miou']:.1f}" for r in recs)
        lines.append(f"| {LABELS[name]} | {by_seed} | "
                     f"{spread} | " + " | ".join(f"{v:.1f}" for v in np.nanmean(iou, 0)) + f" | {colour:.1f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, nargs="?")
    ap.add_argument("--results", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--recipes", default=",".join(r for r in RECIPES if "init" not in RECIPES[r]))
    ap.add_argument("--init", type=Path, help="checkpoint the init recipe starts from")
    ap.add_argument("--table-only", action="store_true")
    args = ap.parse_args(argv)
    recipes = [r.strip() for r in args.recipes.split(",") if r.strip()]
    unknown = [r for r in recipes if r not in RECIPES]
    if unknown:
        print(f"error: --recipes: unknown recipe(s) {', '.join(unknown)} (known: {', '.join(RECIPES)})",
              file=sys.stderr)
        return 1
    if not args.table_only:
        if args.dataset is None:
            print("error: a dataset is needed unless --table-only", file=sys.stderr)
            return 1
        from ctem.console import set_quiet

        set_quiet(True)
        run(args.dataset, args.results, recipes, [int(s) for s in args.seeds.split(",")], args.epochs, args.init)
    print("\n".join(table(args.results)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
