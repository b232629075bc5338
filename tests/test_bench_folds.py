"""tools/bench_folds.py: each trial the test split of one fold, and the pooled score from the folds' summed
confusions, checked against the IoU computed by hand."""

import json
from pathlib import Path

import numpy as np
import pytest
from tools_fixtures import load_tool


def _tool():
    return load_tool("bench_folds")


def _iou(cm: np.ndarray) -> np.ndarray:
    """Per-class IoU by hand (NaN for a class in neither truth nor prediction), independent of the tool."""
    tp = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - tp
    return np.array([t / u if u > 0 else np.nan for t, u in zip(tp, union, strict=True)])


def _fold(results: Path, trial: str, confusion, colour, test_images: int) -> None:
    folder = results / f"{trial}-s0"
    (folder / "runs").mkdir(parents=True)
    (folder / "studies.json").write_text(json.dumps({"dataset": {"classes": ["soil", "rock"],
                                                                 "images": {"test": test_images}}}))
    iou = _iou(np.asarray(confusion, float))
    rec = {"spec": {"model": "dabnet-lite", "size": [256, 256], "augment": True, "seed": 0, "class_weight_c": 10.0},
           "seed": 0, "epochs": 10, "confusion": confusion, "miou": float(np.nanmean(iou)),
           "iou": [None if np.isnan(v) else float(v) for v in iou],
           "colour": {"miou": float(np.nanmean(_iou(np.asarray(colour, float)))), "confusion": colour}}
    (folder / "runs" / "dabnet-lite.json").write_text(json.dumps(rec))


def test_every_trial_tests_once_and_val_falls_back():
    tool = _tool()
    trials = ["a", "b", "c"]
    assert tool.folds(trials, ("b", "c")) == [("a", "b"), ("b", "c"), ("c", "b")]
    with pytest.raises(SystemExit, match="--val"):
        tool.folds(["a", "b"], ("a", "z"))


def test_pooled_score_is_the_iou_of_the_summed_confusions(tmp_path):
    tool = _tool()
    # fold a has no rock at all, and predicts none: its rock IoU is undefined, not a zero
    _fold(tmp_path, "a", [[90, 0], [0, 0]], [[50, 40], [0, 0]], 3)
    _fold(tmp_path, "b", [[30, 10], [20, 40]], [[20, 20], [20, 40]], 5)
    lines = tool.table(tmp_path)
    cells = [[c.strip().strip("*") for c in ln.strip("|").split("|")] for ln in lines[2:]]
    rows = {c[0].split("*")[0].split(" (")[0] if not c[0].startswith("mean") else c[0]: c for c in cells}
    # by hand: summed [[120, 10], [20, 40]]: soil 120 / (130 + 140 - 120) = 0.8, rock 40 / (60 + 50 - 40) = 4/7
    pooled = rows["pooled"]
    assert pooled[3] == f"{100 * (0.8 + 4 / 7) / 2:.1f}"
    assert pooled[4:6] == ["80.0", f"{400 / 7:.1f}"]
    assert rows["a"][2:4] == ["3", "100.0"] and rows["a"][5] == "-"
    # fold b: soil 30 / (40 + 50 - 30) = 0.5, rock 40 / (60 + 50 - 40) = 4/7
    assert rows["b"][3] == f"{100 * (0.5 + 4 / 7) / 2:.1f}"
    mean = rows["mean of 2 folds (min-max)"]
    assert mean[3] == f"{(100 + 100 * (0.5 + 4 / 7) / 2) / 2:.1f} ({100 * (0.5 + 4 / 7) / 2:.1f}-100.0)"
