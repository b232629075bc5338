"""``ctem map`` on the synthetic yard against its ground-truth terrain (issue 33's goals).

Steps (each resumable in ``--work``): a bench yard (``--trials`` x ``--frames`` at ``--height`` x ``--width``, the
realistic sensor by default, and the same yard with the ideal sensor), propagate-labels on it (timed: the cost
baseline), maps from the ground truth and from the propagated labels (timed, pictures off), a training yard of
``--train-trials`` other trials rendered at the network's input size (``--train-size``), build-splits from its
ground truth, a DABNet-Lite training on all its samples (``--epochs``), fit-properties and predict-properties
(every frame) on the bench yard, the map from those predictions with the properties, evaluate-routes (per-image
route scores) and the same route samples read from the maps.

Tables printed:

* accuracy: class accuracy over the cells seen in >= 3 frames against the yard's class at the cell centre
  (``Yard.class_at``: what covers the ground there, rocks included), height RMSE against the terrain heightfield
  (``Yard.height_at`` via a vertical ray: cells whose truth is a terrain class), per source and sensor;
* routes: full-scale error and coverage of N and phi at the in-situ samples, read from the map (mixture mean
  and std of the cell under the wheel's contact point) beside evaluate-routes' per-image scores;
* cost: seconds per frame of map (fusion, no pictures) and of propagate-labels in the same run, and the ratio;
* memory: peak RSS of a map run in a fresh process fusing every 4th frame and every frame of the same trial.

    python tools/bench_map.py [--work /tmp/ctem-bench-map] [--trials 2] [--frames 40] [--height 540]
        [--width 960] [--train-trials 24] [--epochs 20] [--train-size 135x240]

The bench yard is at ``ctem synth``'s own size by default: the realistic sensor's depth-to-colour registration
error is one pixel at any size, so its error on the ground shrinks as the image grows (at 240x135 a pixel's
footprint is about a 2 cm cell).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TERRAIN = (0, 1, 2, 3)


def yard_truth(coll: Path, trial: str, attrs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(class, top-surface height) of the yard at every cell centre (the yard rebuilt from the recording)."""
    import open3d as o3d

    from ctem.io.layout import Collection
    from ctem.io.recording import Recording
    from ctem.synth.generate import make_trial

    c = Collection.open(coll)
    with Recording(c.trial(trial).recording_path) as rec:
        src = json.loads(rec.attrs["root"]["source"])
        n, (H, W) = rec.num_frames, rec.shape
    synth = make_trial(src["seed"], src["trial_index"], n, H, W, c.classes, src["true_clock_offset"],
                       src.get("sensor", "ideal"))
    rows, cols = attrs["shape"]
    s = attrs["cell"]
    x0, y0 = attrs["origin"]
    xs, ys = np.meshgrid(x0 + (np.arange(cols) + 0.5) * s, y0 + (np.arange(rows) + 0.5) * s)
    xy = np.stack([xs.ravel(), ys.ravel()], 1)
    cls = synth.yard.class_at(xy).reshape(rows, cols)
    rays = np.concatenate([xy, np.full((len(xy), 1), 3.0), np.tile([0.0, 0.0, -1.0], (len(xy), 1))], 1)
    hit = synth.yard.scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    return cls, (3.0 - hit["t_hit"].numpy()).reshape(rows, cols)


def score_map(coll: Path, out: Path) -> dict:
    from ctem.mapping import read_map

    acc_n = acc_ok = 0
    sq = []
    per_class = np.zeros((2, 6))
    for d in sorted(p for p in out.iterdir() if (p / "map.h5").is_file()):
        attrs, g = read_map(d / "map.h5")
        cls, z = yard_truth(coll, d.name, attrs)
        seen = (g["frames"] >= 3) & (g["class"] != 255)
        acc_n += int(seen.sum())
        acc_ok += int((g["class"][seen] == cls[seen]).sum())
        for k in range(6):
            s = seen & (cls == k)
            per_class[0, k] += s.sum()
            per_class[1, k] += (g["class"][s] == k).sum()
        terr = seen & np.isin(cls, TERRAIN) & np.isfinite(z)
        sq.append(g["height_mean"][terr] - z[terr])
    err = np.concatenate(sq)
    return {"cells": acc_n, "accuracy": acc_ok / max(acc_n, 1), "rmse": float(np.sqrt(np.mean(err**2))),
            "bias": float(err.mean()), "per_class": (per_class[1] / np.maximum(per_class[0], 1)).tolist()}


def timed(fn):
    t = time.perf_counter()
    r = fn()
    return r, time.perf_counter() - t


def frames_of(coll: Path) -> int:
    from ctem.io.layout import Collection
    from ctem.io.recording import Recording

    n = 0
    for t in Collection.open(coll).trials():
        with Recording(t.recording_path) as r:
            n += r.num_frames
    return n


def route_from_map(coll: Path, maps: Path) -> dict:
    """N and phi route scores with the mixture read from the map cell under every usable in-situ sample."""
    from ctem.io.layout import Collection
    from ctem.mapping import read_map
    from ctem.properties.fit_collection import trial_estimates
    from ctem.properties.routes import score_route

    c = Collection.open(coll)
    pairs: dict[str, list] = {k: [] for k in ("N_mean", "N_std", "N", "phi_mean", "phi_std", "phi")}
    for t in c.trials():
        attrs, g = read_map(maps / t.id / "map.h5")
        te = trial_estimates(t, c.classes)
        R = np.asarray(attrs["T_map_world"])[:3, :3]
        for s in te.samples.values():
            ok = s.ok
            p = s.position[ok] @ R.T
            col = np.floor((p[:, 0] - attrs["origin"][0]) / attrs["cell"]).astype(int)
            row = np.floor((p[:, 1] - attrs["origin"][1]) / attrs["cell"]).astype(int)
            inside = (row >= 0) & (row < attrs["shape"][0]) & (col >= 0) & (col < attrs["shape"][1])
            row, col = row[inside], col[inside]
            have = np.isfinite(g["N_mean"][row, col])
            for prop in ("N", "phi"):
                pairs[f"{prop}_mean"].append(g[f"{prop}_mean"][row, col][have])
                pairs[f"{prop}_std"].append(g[f"{prop}_std"][row, col][have])
                pairs[prop].append(getattr(s, prop)[ok][inside][have])
    cat = {k: np.concatenate(v) for k, v in pairs.items()}
    return {prop: score_route(cat[f"{prop}_mean"], cat[f"{prop}_std"], cat[prop], prop).to_dict()
            for prop in ("N", "phi")}


PEAK = """
import resource, sys
from ctem.console import set_quiet
from ctem.mapping import MapParams, run_map
set_quiet(True)
run_map(sys.argv[1], sys.argv[2], params=MapParams(source="ground_truth", every=int(sys.argv[3]), pictures=False),
        trials=[sys.argv[4]], overwrite=True)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def peak_rss(coll: Path, out: Path, every: int, trial: str) -> float:
    r = subprocess.run([sys.executable, "-c", PEAK, str(coll), str(out), str(every), trial], capture_output=True,
                       text=True, check=True)
    return int(r.stdout.strip().splitlines()[-1]) / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/ctem-bench-map"))
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--height", type=int, default=540)
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--train-trials", type=int, default=24, help="trials of the training yard")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--train-size", default="135x240", help="HxW of the training yard's images and of the network's "
                    "input")
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from ctem.console import set_quiet
    from ctem.labels.propagation import PropagationParams, propagate_collection
    from ctem.mapping import MapParams, run_map
    from ctem.properties.evaluate import evaluate_routes
    from ctem.properties.fit_collection import fit_properties
    from ctem.properties.params import PredictParams, RouteParams
    from ctem.properties.predict import predict_properties
    from ctem.seg.config import TrainConfig
    from ctem.seg.train import train
    from ctem.splits import SplitParams, build_splits
    from ctem.synth.generate import SynthParams, synth_collection

    set_quiet(True)
    w = a.work
    w.mkdir(parents=True, exist_ok=True)
    log: dict[str, float] = {}

    def step(name: str, path: Path, fn) -> None:
        if path.exists():
            print(f"[{name}: kept {path}]", flush=True)
            return
        _, s = timed(fn)
        log[name] = s
        print(f"[{name}: {s:.1f} s]", flush=True)

    real, ideal = w / "yard", w / "yard_ideal"
    step("synth bench yard", real, lambda: synth_collection(real, params=SynthParams(
        a.trials, a.frames, a.height, a.width, a.seed, key_every=10)))
    step("synth bench yard, ideal sensor", ideal, lambda: synth_collection(ideal, params=SynthParams(
        a.trials, a.frames, a.height, a.width, a.seed, key_every=10, sensor="ideal")))
    n_frames = frames_of(real)
    prop_t = {}
    for coll in (real, ideal):  # always run (and timed): the cost baseline of this run
        _, prop_t[coll.name] = timed(lambda coll=coll: propagate_collection(
            coll, params=PropagationParams(workers=1), overwrite=True))
        print(f"[propagate-labels {coll.name}: {prop_t[coll.name]:.1f} s]", flush=True)
    map_t = {}
    results = {}
    for coll in (real, ideal):
        for source in ("ground_truth", "labels"):
            out = w / f"map_{coll.name}_{source}"
            _, s = timed(lambda out=out, coll=coll, source=source: run_map(
                coll, out, params=MapParams(source=source, pictures=False), overwrite=True))
            map_t[(coll.name, source)] = s
            results[(coll.name, source)] = score_map(coll, out)
    # a trained network's predictions
    train_yard, ds, run = w / "train_yard", w / "train_dataset", w / f"train_run_{a.epochs}"
    th, tw = (int(v) for v in a.train_size.split("x"))
    step("synth training yard", train_yard, lambda: synth_collection(train_yard, params=SynthParams(
        a.train_trials, a.frames, th, tw, a.seed + 100, key_every=10)))
    step("build-splits", ds, lambda: build_splits(train_yard, ds, params=SplitParams(label_source="ground_truth")))

    def train_all():  # every sample of the training yard's dataset (about 17 a trial after thinning)
        s = json.loads((ds / "splits.json").read_text())
        items = [(ds / x["image"], ds / x["annotation"]) for x in s["samples"]]
        train(ds, run, items=items, config=TrainConfig(epochs=a.epochs, size=(th, tw), validate=False, seed=0))

    step("train DABNet-Lite", run / "checkpoint.pt", train_all)
    props = w / "fit" / "properties.json"
    step("fit-properties", props.parent, lambda: fit_properties(real, props.parent))
    preds = w / f"predictions_{a.epochs}"
    step("predict-properties", preds, lambda: predict_properties(real, run / "checkpoint.pt", props, preds,
                                                                params=PredictParams(every=1, pictures=0)))
    out = w / "map_yard_predictions"
    _, s = timed(lambda: run_map(real, out, params=MapParams(source="predictions", predictions=preds,
                                                            properties=props, pictures=False), overwrite=True))
    map_t[("yard", "predictions")] = s
    results[("yard", "predictions")] = score_map(real, out)
    routes = w / f"routes_{a.epochs}"
    step("evaluate-routes", routes, lambda: evaluate_routes(real, run / "checkpoint.pt", props, out=routes,
                                                            params=RouteParams(lookahead=15.0, every=1)))
    per_image = json.loads((routes / "routes.json").read_text())
    for source in ("ground_truth", "labels"):
        run_map(real, w / f"map_props_{source}", params=MapParams(source=source, properties=props, pictures=False),
                overwrite=True)

    print(f"\n## Accuracy against the yard ({a.trials} trials x {a.frames} frames at {a.width}x{a.height}, cell "
          f"0.02 m, cells seen in >= 3 frames)\n")
    print("| sensor | source | cells | class accuracy | goal | height RMSE (m) | bias (m) | goal (m) | "
          "soil | stony soil | gravel | bedrock | rock | background |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (cname, source), r in results.items():
        goal = "0.90" if source == "predictions" else "0.98"
        sensor = "ideal" if cname.endswith("ideal") else "realistic"
        print(f"| {sensor} | {source} | {r['cells']} | {r['accuracy']:.4f} | {goal} | {r['rmse']:.4f} | "
              f"{r['bias']:+.4f} | 0.02 | " + " | ".join(f"{v:.3f}" for v in r["per_class"]) + " |")
    print("\n## Properties along the driven route (realistic sensor; full-scale error, coverage)\n")
    print("| where the mixture is read | N error | N coverage | phi error | phi coverage | samples |")
    print("|---|---|---|---|---|---|")
    for name, key in (("per image, network (evaluate-routes)", "network"),
                      ("per image, oracle labels (evaluate-routes)", "oracle")):
        b = per_image.get(key)
        if b:
            print(f"| {name} | {b['N']['full_scale_error']:.4f} | {b['N']['coverage']:.3f} | "
                  f"{b['phi']['full_scale_error']:.4f} | {b['phi']['coverage']:.3f} | {b['N']['samples']} |")
    for name, m in (("map from predictions", w / "map_yard_predictions"),
                    ("map from ground truth", w / "map_props_ground_truth"),
                    ("map from propagated labels", w / "map_props_labels")):
        r = route_from_map(real, m)
        print(f"| {name} | {r['N']['full_scale_error']:.4f} | {r['N']['coverage']:.3f} | "
              f"{r['phi']['full_scale_error']:.4f} | {r['phi']['coverage']:.3f} | {r['N']['samples']} |")
    print("\n## Cost per frame (this machine, same run; map without pictures)\n")
    print("| sensor | propagate-labels s/frame | map ground_truth s/frame | map labels s/frame | ratio labels map / "
          "propagate |")
    print("|---|---|---|---|---|")
    for cname in (real.name, ideal.name):
        pf = prop_t[cname] / n_frames
        m_gt = map_t[(cname, "ground_truth")] / n_frames
        m_lab = map_t[(cname, "labels")] / n_frames
        print(f"| {'ideal' if cname.endswith('ideal') else 'realistic'} | {pf:.4f} | {m_gt:.4f} | {m_lab:.4f} | "
              f"{m_lab / pf:.3f} |")
    print("\n## Memory (peak RSS of a map run in a fresh process, trial_000 of the realistic yard)\n")
    print("| frames fused | peak RSS (MiB) |")
    print("|---|---|")
    for every in (4, 1):
        rss = peak_rss(real, w / f"rss_{every}", every, "trial_000")
        print(f"| {len(range(0, a.frames, every))} | {rss:.0f} |")
    print("\nsteps timed: " + ", ".join(f"{k} {v:.0f} s" for k, v in log.items()))


if __name__ == "__main__":
    main()
