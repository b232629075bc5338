"""``ctem validate``: a clean dataset passes, each planted fault is caught and named."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image
from splits_fixtures import make_collection

from ctem.cli import main
from ctem.io.labels import read_label, write_label
from ctem.splits import SplitParams, build_splits, validate_dataset


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("validate")
    coll = make_collection(root / "coll", (5, 4, 6, 5, 4), seed=7, partial=("trial_002",))
    out = root / "ds"
    build_splits(coll, out, params=SplitParams(ratios=(0.6, 0.2, 0.2), label_source="ground_truth",
                                               partial_trials=["trial_002"], pack=["all"]))
    return out


@pytest.fixture()
def ds(built, tmp_path) -> Path:
    out = tmp_path / "ds"
    shutil.copytree(built, out)
    return out


def _meta(ds: Path) -> dict:
    return json.loads((ds / "splits.json").read_text())


def _save(ds: Path, meta: dict) -> None:
    (ds / "splits.json").write_text(json.dumps(meta, indent=2))


def _first(ds: Path, split: str) -> dict:
    return next(s for s in _meta(ds)["samples"] if s["split"] == split)


def _has(problems: list[str], *words: str) -> bool:
    return any(all(w in p for w in words) for p in problems)


def test_clean_dataset_is_valid(built):
    assert validate_dataset(built) == []
    assert main(["validate", str(built)]) == 0


def test_duplicated_trial(ds):
    """One sample of the val trial planted in train (files moved, stats updated): the trial is in two splits."""
    meta = _meta(ds)
    s = next(x for x in meta["samples"] if x["split"] == "val")
    for key, folder in (("image", "img_dir"), ("annotation", "ann_dir")):
        new = f"{folder}/train/{s['stem']}.png"
        (ds / s[key]).rename(ds / new)
        s[key] = new
    s["split"] = "train"
    _save(ds, meta)
    problems = validate_dataset(ds)
    assert _has(problems, f"trial {s['trial']} sits in 2 splits", "in train", "in val")
    assert main(["validate", str(ds)]) == 1


def test_missing_label(ds):
    s = _first(ds, "test")
    (ds / s["annotation"]).unlink()
    problems = validate_dataset(ds)
    assert _has(problems, str(ds / s["annotation"]), "file not found", "field annotation")


def test_bad_label_value(ds):
    s = _first(ds, "val")
    lab = read_label(ds / s["annotation"])
    lab[3, 4] = 7
    write_label(ds / s["annotation"], lab)
    problems = validate_dataset(ds)
    assert _has(problems, str(ds / s["annotation"]), "label values [7] are not in the class map")


def test_wrong_label_size_and_non_rgb_image(ds):
    s = _first(ds, "val")
    write_label(ds / s["annotation"], np.zeros((10, 10), np.uint8))
    t = _first(ds, "test")
    Image.open(ds / t["image"]).convert("L").save(ds / t["image"])
    problems = validate_dataset(ds)
    assert _has(problems, str(ds / s["annotation"]), "does not match the frame size")
    assert _has(problems, str(ds / t["image"]), "must be 8-bit RGB")


def test_partial_sample_outside_train(ds):
    meta = _meta(ds)
    s = next(x for x in meta["samples"] if x["split"] == "test")
    s["kind"] = "partial"
    _save(ds, meta)
    assert _has(validate_dataset(ds), s["stem"], "partial sample in split test")


def test_partial_annotation_must_be_the_annotation_of_a_partial_sample(ds):
    meta = _meta(ds)
    s = next(x for x in meta["samples"] if x["kind"] == "partial")
    write_label(ds / s["partial_annotation"], read_label(ds / s["full_annotation"]))
    assert _has(validate_dataset(ds), str(ds / s["annotation"]), "differs from", "kind is partial")


def test_orphan_file_and_misplaced_path(ds):
    shutil.copy(ds / _first(ds, "train")["image"], ds / "img_dir" / "train" / "stray.png")
    meta = _meta(ds)
    s = next(x for x in meta["samples"] if x["split"] == "val")
    s["stem"] = "other_000001"
    meta["trials"][0]["kept"] += 1
    _save(ds, meta)
    problems = validate_dataset(ds)
    assert _has(problems, "stray.png: not listed in splits.json")
    assert _has(problems, "stem should be <trial>_<frame:06d>")
    assert _has(problems, "field image is img_dir/val/", "the layout puts it at img_dir/val/other_000001.png")
    assert _has(problems, "trials/0 (trial_000): says")


def test_stats_disagreeing_with_labels(ds):
    stats = json.loads((ds / "stats.json").read_text())
    stats["splits"]["train"]["class_pixels"][0] += 5
    stats["splits"]["train"]["labelled_pixels"] += 5
    stats["splits"]["val"]["images"] += 1
    (ds / "stats.json").write_text(json.dumps(stats))
    problems = validate_dataset(ds)
    assert _has(problems, "splits/train/class_pixels", "differ from the labels in ann_dir/train")
    assert _has(problems, "splits/train/class_proportions are not class_pixels / labelled_pixels")
    assert _has(problems, "splits/val/images")


def test_near_duplicate_across_splits(ds):
    a, b = _first(ds, "train"), _first(ds, "test")
    shutil.copy(ds / a["image"], ds / b["image"])
    problems = validate_dataset(ds)
    assert _has(problems, "near-duplicate pair across splits", f"train/{a['stem']}", f"test/{b['stem']}")
    # the pack of test still holds the original pixels
    assert _has(problems, "pack/test.h5", "differs from its PNG files")


def test_schema_and_missing_files(ds, tmp_path):
    meta = _meta(ds)
    del meta["samples"][0]["kind"]
    _save(ds, meta)
    (ds / "stats.json").unlink()
    problems = validate_dataset(ds)
    assert _has(problems, "splits.json", "'kind' is a required property", "schema splits")
    assert _has(problems, "stats.json: file not found")
    assert validate_dataset(tmp_path / "nowhere") == [f"{tmp_path / 'nowhere'}: dataset folder not found"]


def test_pack_stems_out_of_order(ds):
    with h5py.File(ds / "pack" / "train.h5", "r+") as f:
        stems = f["stem"][()]
        f["stem"][...] = stems[::-1]
    assert _has(validate_dataset(ds), "pack/train.h5", "stems differ")


def test_benchmark_fixture_dataset_is_valid(tmp_path):
    """The tiny dataset the segmentation tests write by hand follows the same layout."""
    from seg_fixtures import make_tiny_dataset

    root = make_tiny_dataset(tmp_path / "tiny", n_partial=3)
    assert validate_dataset(root) == []
