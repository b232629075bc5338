"""Inputs for the ``ctem report`` tests, made once per test session through the command line (so that a change
of a stage's library signature does not break them): a synthetic yard (3 trials x 12 frames at 90x160, a key
every 4th frame) with propagated labels, partial labels, a review queue for one trial and a dataset; a
benchmark folder and a properties folder whose JSON files follow their schemas (training a network or
fitting properties would take minutes).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

from ctem.cli import main
from ctem.io.schema import write_json

TRIALS, FRAMES, H, W, KEY_EVERY = 3, 12, 90, 160, 4
_CACHE: dict[str, dict[str, Path]] = {}

CLASSES = ["soil", "stony soil", "gravel", "bedrock", "rock", "background"]


def _picture(path: Path, seed: int, size: tuple[int, int] = (120, 200)) -> None:
    rng = np.random.default_rng(seed)
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([(xx * 255 // w), (yy * 255 // h), np.full_like(xx, 90 + 40 * seed % 120)], -1)
    img = np.clip(img + rng.integers(0, 30, img.shape), 0, 255).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img, "RGB").save(path)


def _run(*args: str) -> None:
    code = main(["-q", *args])
    assert code == 0, f"ctem {' '.join(args)} exited {code}"


def benchmark_json(dataset: Path) -> dict:
    k = len(CLASSES)
    rng = np.random.default_rng(7)
    runs = []
    for i, model in enumerate(("dabnet-lite", "dabnet")):
        cm = rng.integers(0, 3000, (k, k)) + np.diag(rng.integers(5000, 20000, k))
        iou = [float(cm[c, c] / (cm[c].sum() + cm[:, c].sum() - cm[c, c])) for c in range(k)]
        recall = [float(cm[c, c] / cm[c].sum()) for c in range(k)]
        runs.append({
            "name": model, "model": model, "options": {}, "batch_size": 8, "train_images": 6, "epochs": 2,
            "train_seconds": 12.5 + i, "final_loss": 0.25 - 0.05 * i, "loader_share": 0.1,
            "miou": float(np.mean(iou)), "pixel_accuracy": float(np.trace(cm) / cm.sum()),
            "mean_accuracy": float(np.mean(recall)), "iou": iou, "recall": recall, "confusion": cm.tolist(),
            "params": 120_000 * (i + 1), "gmac": 1.5 * (i + 1), "torch_gflops": 3.0 * (i + 1),
            "latency_ms": {"cpu": 40.0 + 10 * i}, "fps": {"cpu": 25.0 - 5 * i},
            "checkpoint": f"runs/{model}/checkpoint.pt", "full_ratio": None, "n_full": None, "n_partial": None,
        })
    return {
        "version": 1, "study": "none", "dataset": str(dataset), "classes": CLASSES,
        "budget": {"epochs": 2, "size": [45, 80], "device": "cpu", "batch_size": 8, "seed": 0, "augment": False,
                   "note": "Toy budget (2 epoch(s) at 45x80 on cpu): these figures show the pipeline working and "
                           "are not comparable with the paper's."},
        "profile": {"size": [90, 160], "cpu_threads": 2, "warmup": 1, "repeats": 3, "devices": ["cpu"]},
        "runs": runs,
        "files": {"table": "table.md", "pictures": ["confusion_dabnet-lite.png", "predictions_dabnet-lite.png"]},
    }


def properties_json() -> dict:
    classes = []
    for i, name in enumerate(CLASSES):
        fit = i < 3
        classes.append({"id": i, "name": name, "drivable": i < 4, "source": "fit" if fit else "class map",
                        "samples": 100 * (i + 1) if fit else 0,
                        "N": {"mu": 1.5 - 0.2 * i, "sigma": 0.05 + 0.01 * i},
                        "phi": {"mu": 30.0 + 3.5 * i, "sigma": 2.0 + 0.5 * i}})
    return {"version": 1, "generator": "tests/report_fixtures.py", "class_map": "ctem",
            "units": {"N": "1", "phi": "deg"},
            "data": {"collection": "yard", "trials": ["trial_000"], "wheel_samples": 5000, "used_samples": 600,
                     "skipped": {"acceleration": 12, "terrain junction": 30}},
            "label_check": {"samples": 500, "agreement": 0.97}, "classes": classes}


def routes_json() -> dict:
    def block(e_n, e_phi):
        return {"N": {"samples": 321, "full_scale_error": e_n, "coverage": 0.61, "implied_coverage": 0.7},
                "phi": {"samples": 321, "full_scale_error": e_phi, "coverage": 0.58, "implied_coverage": 0.69}}
    return {"version": 1, "generator": "tests/report_fixtures.py", "lookahead_s": 10.0,
            "full_scale": {"N": [0.0, 2.0], "phi": [0.0, 90.0]},
            "definitions": {"full_scale_error": "mean |predicted - in-situ| / full scale",
                            "coverage": "share within one predicted std"},
            "paper": {"full_scale_error": {"N": 0.125, "phi": 0.108}, "coverage": {"N": 0.585, "phi": 0.623}},
            "gaussian_nominal_coverage": 0.6826894921370859,
            "counts": {"frames": 12, "pairs": 321}, "network": block(0.0912, 0.0634), "oracle": block(0.0301, 0.05)}


def make_inputs(tmp_path_factory, yard: Path) -> dict[str, Path]:
    """The report's inputs (made once per session from a copy of ``yard``, the session's ``small_yard``):
    ``collection``, ``dataset``, ``benchmark``, ``properties``."""
    if "inputs" in _CACHE:
        return _CACHE["inputs"]
    root = tmp_path_factory.mktemp("report_inputs")
    coll, ds = root / "yard", root / "dataset"
    shutil.copytree(yard, coll)
    _run("propagate-labels", str(coll))
    _run("make-partial", str(coll))
    _run("build-splits", str(coll), str(ds))
    review = {"frames": [{"frame": f, "doubt": round(0.1 + 0.8 * abs(np.sin(f)), 4)} for f in range(FRAMES)]}
    (coll / "trials" / "trial_000" / "review.json").write_text(json.dumps(review))
    bench = root / "benchmark"
    bench.mkdir()
    write_json(bench / "benchmark.json", benchmark_json(ds), "benchmark")
    (bench / "table.md").write_text("# Comparison of segmentation models (cf. Table V)\n\n| Method | mIoU |\n")
    _picture(bench / "confusion_dabnet-lite.png", 1)
    _picture(bench / "predictions_dabnet-lite.png", 2)
    props = root / "properties"
    write_json(props / "fit" / "properties.json", properties_json(), "properties")
    _picture(props / "fit" / "histograms.png", 3)
    write_json(props / "routes" / "routes.json", routes_json(), "routes")
    _picture(props / "routes" / "route_trial_000.png", 4)
    _picture(props / "maps" / "pictures" / "trial_000_000000.png", 5)
    (props / "maps" / "maps.h5").write_bytes(b"")  # only its name matters to the report
    _CACHE["inputs"] = {"collection": coll, "dataset": ds, "benchmark": bench, "properties": props}
    return _CACHE["inputs"]
