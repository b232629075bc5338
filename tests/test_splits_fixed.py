"""``build-splits --val-trials/--test-trials``: trials fixed to a split (a chosen fold of a cross-validation), the
others assigned by the ratios, or, with both lists, every other trial in train; contradictions refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from splits_fixtures import make_collection

from ctem.cli import main
from ctem.errors import CtemError
from ctem.splits import SplitParams, build_splits, validate_dataset

FRAMES = (8, 6, 10, 8, 12, 6)  # 50 frames in 6 trials


@pytest.fixture(scope="module")
def collection(tmp_path_factory) -> Path:
    return make_collection(tmp_path_factory.mktemp("fixed") / "coll", FRAMES, seed=3, partial=("trial_005",))


def _split_of(ds: Path) -> dict[str, str]:
    """trial -> split, read from the written samples (not from the report)."""
    samples = json.loads((ds / "splits.json").read_text())["samples"]
    out: dict[str, str] = {}
    for s in samples:
        assert out.setdefault(s["trial"], s["split"]) == s["split"]
    return out


def test_a_fold_puts_every_other_trial_in_train(collection, tmp_path):
    out = tmp_path / "fold"
    rep = build_splits(collection, out, params=SplitParams(label_source="ground_truth", val_trials=("trial_004",),
                                                           test_trials=("trial_000",)))
    assert _split_of(out) == {"trial_000": "test", "trial_001": "train", "trial_002": "train", "trial_003": "train",
                              "trial_004": "val", "trial_005": "train"}
    assert rep.assignment.method == "fixed"
    assert rep.images == {"train": 6 + 10 + 8 + 6, "val": 12, "test": 8}
    params = json.loads((out / "splits.json").read_text())["parameters"]
    assert params["val_trials"] == ["trial_004"] and params["test_trials"] == ["trial_000"]
    assert validate_dataset(out) == []


def test_one_list_fixes_its_trials_and_the_ratios_place_the_rest(collection, tmp_path):
    for seed in (0, 1, 2):
        out = tmp_path / f"ds{seed}"
        build_splits(collection, out, params=SplitParams(label_source="ground_truth", test_trials=("trial_004",),
                                                         seed=seed))
        split = _split_of(out)
        assert split["trial_004"] == "test"
        assert "val" in split.values() and sum(v == "train" for v in split.values()) >= 2


def test_cli_fold_and_contradictions(collection, tmp_path, capsys):
    out = tmp_path / "cli"
    base = ["build-splits", str(collection), str(out), "--label-source", "ground_truth"]
    assert main(["--quiet", *base, "--val-trials", "trial_001", "--test-trials", "trial_002,trial_003"]) == 0
    assert _split_of(out)["trial_003"] == "test" and _split_of(out)["trial_000"] == "train"
    capsys.readouterr()
    bad = tmp_path / "bad"
    cases = [
        (["--val-trials", "trial_001", "--test-trials", "trial_001"], "also in val_trials"),
        (["--partial-trials", "trial_005", "--test-trials", "trial_005"], "also in partial_trials"),
        (["--test-trials", "trial_009"], "no trial 'trial_009'"),
        (["--test-trials", "../trial_000"], "not a plain name"),
    ]
    for extra, message in cases:
        assert main(["build-splits", str(collection), str(bad), "--label-source", "ground_truth", *extra]) == 1
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err
        assert not bad.exists()


def test_every_trial_fixed_away_from_train_is_refused(tmp_path):
    coll = make_collection(tmp_path / "coll", (6, 6, 6), seed=4)
    with pytest.raises(CtemError, match="cannot fill"):
        build_splits(coll, tmp_path / "ds", params=SplitParams(label_source="ground_truth", val_trials=("trial_000",),
                                                               test_trials=("trial_001", "trial_002")))
    assert not (tmp_path / "ds").exists()
