"""``ctem build-splits``: trials in one split, target ratios, thinning, partial trials, the mmseg folder pair,
stats, packs, determinism and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from splits_fixtures import make_collection, write_trial

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.classes import default_ctem
from ctem.io.labels import read_label, read_rgb
from ctem.io.recording import Recording
from ctem.splits import SplitParams, build_splits, validate_dataset
from ctem.splits.pack import PackedSplit
from ctem.stage import ParamError

SPLITS = ("train", "val", "test")
RATIOS = (0.7, 0.13, 0.17)
FRAMES = (8, 6, 10, 8, 12, 6, 8, 10, 6, 8)  # 82 frames in 10 trials


@pytest.fixture(scope="session")
def collection(tmp_path_factory) -> Path:
    """10 trials, the rover moving 10 cm per frame (no frame is thinned); partial masks on two trials."""
    root = tmp_path_factory.mktemp("splits") / "coll"
    return make_collection(root, FRAMES, seed=1, folders=("ground_truth", "annotations"),
                           partial=("trial_001", "trial_004"))


@pytest.fixture(scope="session")
def dataset(collection, tmp_path_factory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("splits_out") / "ds"
    report = build_splits(collection, out,
                          params=SplitParams(ratios=RATIOS, label_source="ground_truth", seed=0, pack=("all",)))
    return out, report


def _samples(ds: Path) -> list[dict]:
    return json.loads((ds / "splits.json").read_text())["samples"]


def _stems(folder: Path) -> set[str]:
    return {p.stem for p in folder.glob("*.png")}


def test_no_trial_in_two_splits_and_ratios_within_5_points(dataset):
    ds, report = dataset
    samples = _samples(ds)
    by_trial: dict[str, set[str]] = {}
    for s in samples:
        by_trial.setdefault(s["trial"], set()).add(s["split"])
    assert len(by_trial) == 10 and all(len(v) == 1 for v in by_trial.values())
    # the same from the folders alone: the trial prefix of every file stem, per split folder
    prefixes = {s: {stem.rsplit("_", 1)[0] for stem in _stems(ds / "img_dir" / s)} for s in SPLITS}
    assert not (prefixes["train"] & prefixes["val"]) and not (prefixes["train"] & prefixes["test"])
    assert not (prefixes["val"] & prefixes["test"])
    assert sum(len(p) for p in prefixes.values()) == 10
    n = {s: len(list((ds / "img_dir" / s).glob("*.png"))) for s in SPLITS}
    assert sum(n.values()) == sum(FRAMES)  # nothing thinned: the rover moves 10 cm per frame
    for s, r in zip(SPLITS, RATIOS, strict=True):
        assert abs(n[s] / sum(n.values()) - r) <= 0.05, (s, n)
        assert report.achieved[s] == pytest.approx(n[s] / sum(n.values()))


def test_mmseg_folder_pair_same_stems_and_true_content(dataset, collection):
    ds, _ = dataset
    classes = default_ctem()
    for s in SPLITS:
        img, ann = _stems(ds / "img_dir" / s), _stems(ds / "ann_dir" / s)
        assert img == ann and img
    for s in _samples(ds)[::7]:
        image = read_rgb(ds / s["image"])
        with Image.open(ds / s["annotation"]) as im:
            assert im.mode == "L"
        label = read_label(ds / s["annotation"], image.shape[:2], classes)
        with Recording(collection / "trials" / s["trial"] / "recording.h5") as rec:
            np.testing.assert_array_equal(image, rec.color(s["frame"]))
        src = read_label(collection / s["source_label"])
        np.testing.assert_array_equal(label, src)
        assert s["source_label"] == f"trials/{s['trial']}/ground_truth/{s['frame']:06d}.png"
    assert (ds / "classes.json").read_bytes() == (collection / "classes.json").read_bytes()


def test_stats_match_an_independent_count(dataset):
    ds, report = dataset
    stats = json.loads((ds / "stats.json").read_text())
    k = default_ctem().num_classes
    for s in SPLITS:
        counts = np.zeros(k, np.int64)
        files = sorted((ds / "ann_dir" / s).glob("*.png"))
        for f in files:
            lab = np.asarray(Image.open(f))
            counts += np.bincount(lab[lab != 255], minlength=k)[:k]
        st = stats["splits"][s]
        assert st["images"] == len(files)
        assert st["class_pixels"] == counts.tolist()
        assert st["labelled_pixels"] == int(counts.sum())
        np.testing.assert_allclose(st["class_proportions"], counts / counts.sum(), atol=1e-12)
    assert report.stats == stats
    assert report.to_json() == json.loads((ds / "splits.json").read_text())  # the report is splits.json
    assert (ds / "class_proportions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert validate_dataset(ds) == []


def test_packs_hold_the_split(dataset):
    ds, _ = dataset
    samples = _samples(ds)
    for s in SPLITS:
        rows = [x for x in samples if x["split"] == s]
        with PackedSplit(ds / "pack" / f"{s}.h5") as pk:
            assert pk.stems == [x["stem"] for x in rows] and len(pk) == len(rows)
            image, ann = pk[len(pk) - 1]
            np.testing.assert_array_equal(image, read_rgb(ds / rows[-1]["image"]))
            np.testing.assert_array_equal(ann, read_label(ds / rows[-1]["annotation"]))
            with pytest.raises(CtemError, match="out of range"):
                pk[len(pk)]


def test_alternates_for_train_trials_with_partial_masks(dataset, collection):
    ds, _ = dataset
    for s in _samples(ds):
        has_partial = s["trial"] in ("trial_001", "trial_004")
        assert s["kind"] == "full"  # no --partial-trials: every trial trains on its full label
        if s["split"] == "train" and has_partial:
            assert s["full_annotation"] == f"ann_full_dir/train/{s['stem']}.png"
            assert s["partial_annotation"] == f"ann_partial_dir/train/{s['stem']}.png"
            np.testing.assert_array_equal(read_label(ds / s["full_annotation"]), read_label(ds / s["annotation"]))
            np.testing.assert_array_equal(read_label(ds / s["partial_annotation"]),
                                          read_label(collection / "trials" / s["trial"] / "partial" /
                                                     f"{s['frame']:06d}.png"))
        else:
            assert s["full_annotation"] is None and s["partial_annotation"] is None
    assert not (ds / "ann_full_dir" / "val").exists() and not (ds / "ann_partial_dir" / "test").exists()


def test_partial_trials_train_only_on_their_masks(collection, tmp_path):
    ratios = (0.34, 0.33, 0.33)  # trial_004 (12 frames) would go to val or test if it were free
    out = tmp_path / "ds"
    rep = build_splits(collection, out, params=SplitParams(ratios=ratios, label_source="ground_truth",
                                                           partial_trials=["trial_001", "trial_004"]))
    assert "trial_001" in rep.trials["train"] and "trial_004" in rep.trials["train"]
    for s in _samples(out):
        if s["trial"] in ("trial_001", "trial_004"):
            assert s["split"] == "train" and s["kind"] == "partial"
            ann = read_label(out / s["annotation"])
            src = read_label(collection / "trials" / s["trial"] / "partial" / f"{s['frame']:06d}.png")
            np.testing.assert_array_equal(ann, src)
            assert (ann[:, ann.shape[1] // 2:] == 255).all()  # the masks label the left half only
            np.testing.assert_array_equal(read_label(out / s["partial_annotation"]), ann)
            full = read_label(collection / "trials" / s["trial"] / "ground_truth" / f"{s['frame']:06d}.png")
            np.testing.assert_array_equal(read_label(out / s["full_annotation"]), full)
            assert s["source_label"].endswith(f"/partial/{s['frame']:06d}.png")
        else:
            assert s["kind"] == "full"
    assert validate_dataset(out) == []


def test_thinning_keeps_fewer_frames_when_the_rover_stands_still(tmp_path):
    root = tmp_path / "coll"
    root.mkdir()
    default_ctem().save(root / "classes.json")
    moving = np.arange(12) * 0.1
    still = np.concatenate([np.arange(4) * 0.1, np.full(6, 0.3), 0.3 + np.arange(1, 3) * 0.1])  # 6 frames parked
    write_trial(root, "a_moving", moving, seed=5)
    write_trial(root, "b_still", still, seed=5)
    for i in range(2):
        write_trial(root, f"c_other{i}", np.arange(4) * 0.1, seed=10 + i)
    rep = build_splits(root, tmp_path / "ds", params=SplitParams(ratios=(0.5, 0.25, 0.25), label_source="ground_truth"))
    rows = {r["trial"]: r for r in rep.trial_rows}
    assert rows["a_moving"]["kept"] == 12
    # parked for frames 3..9: 4..9 add nothing (same pose, same view), 10 and 11 move on
    assert rows["b_still"]["kept"] == 6 and rows["b_still"]["dropped_still"] == 6
    kept_frames = sorted(s["frame"] for s in _samples(tmp_path / "ds") if s["trial"] == "b_still")
    assert kept_frames == [0, 1, 2, 3, 10, 11]
    # with the pose test off, the image test still catches the parked frames (same view, sensor noise only)
    rep = build_splits(root, tmp_path / "ds2", params=SplitParams(ratios=(0.5, 0.25, 0.25), label_source="ground_truth",
                                                                  min_translation=0.0, min_rotation=0.0))
    rows = {r["trial"]: r for r in rep.trial_rows}
    assert rows["b_still"]["kept"] == 6 and rows["b_still"]["dropped_similar"] == 6
    assert rows["a_moving"]["kept"] == 12


def test_near_duplicates_across_trials_are_dropped_before_assignment(tmp_path):
    """A trial that repeats another's views (same world, same path) adds no frames, so it cannot put a
    near-duplicate pair into two splits, and the ratios are met with the frames that remain."""
    root = tmp_path / "coll"
    root.mkdir()
    default_ctem().save(root / "classes.json")
    for tid, seed in (("a", 1), ("b_clone", 1), ("c", 2), ("d", 3), ("e", 4)):
        write_trial(root, tid, np.arange(6) * 0.1, seed=seed)
    rep = build_splits(root, tmp_path / "ds", params=SplitParams(ratios=(0.5, 0.25, 0.25), label_source="ground_truth"))
    rows = {r["trial"]: r for r in rep.trial_rows}
    assert rows["b_clone"]["kept"] == 0 and rows["b_clone"]["dropped_cross_trial"] == 6
    assert rows["b_clone"]["split"] is None and rows["a"]["kept"] == 6
    assert rep.images == {"train": 12, "val": 6, "test": 6}
    assert validate_dataset(tmp_path / "ds") == []


def test_label_source_annotations_uses_key_frames(collection, tmp_path):
    rep = build_splits(collection, tmp_path / "ds", params=SplitParams(ratios=RATIOS, label_source="annotations"))
    frames = {s["frame"] for s in _samples(tmp_path / "ds")}
    assert frames <= {0, 3, 6, 9}  # annotations every 3rd frame
    assert sum(rep.images.values()) == sum(len(range(0, n, 3)) for n in FRAMES)


def test_determinism_same_seed_same_bytes(collection, tmp_path):
    a = tmp_path / "a"
    b = tmp_path / "b"
    for out in (a, b):
        build_splits(collection, out, params=SplitParams(ratios=RATIOS, label_source="ground_truth", seed=3,
                                                         pack=["val"], partial_trials=["trial_001"]))
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b and len(files_a) > 80
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_cli_build_and_validate(collection, tmp_path):
    out = tmp_path / "ds"
    args = ["--quiet", "build-splits", str(collection), str(out), "--ratios", "0.7,0.13,0.17",
            "--label-source", "ground_truth", "--partial-trials", "trial_004", "--seed", "1"]
    assert main(args) == 0
    assert main(["validate", str(out)]) == 0
    assert main(args) == 1  # exists: refused without --overwrite
    assert main([*args, "--overwrite"]) == 0
    shutil.rmtree(out / "ann_dir" / "val")
    assert main(["validate", str(out)]) == 1


# --- bad input: a clear error, nothing written ------------------------------------------------------


def _fails(match: str, collection: Path, out: Path, ratios=None, **params):
    """``build_splits(collection, out)`` with these parameters (the ratios given first, as before) fails with an
    error matching ``match`` (from the parameters' checks or the build) and writes nothing."""
    if ratios is not None:
        params["ratios"] = ratios
    with pytest.raises(CtemError, match=match):
        build_splits(collection, out, params=SplitParams(**params))
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]


def test_bad_ratios(collection, tmp_path):
    _fails("must sum to 1", collection, tmp_path / "ds", (0.7, 0.2, 0.2), label_source="ground_truth")
    _fails("three positive numbers", collection, tmp_path / "ds", (0.9, 0.1, 0.0), label_source="ground_truth")
    _fails("three positive numbers", collection, tmp_path / "ds", (0.5, 0.5), label_source="ground_truth")
    assert main(["build-splits", str(collection), str(tmp_path / "ds"), "--ratios", "0.7,0.2"]) == 1
    assert main(["build-splits", str(collection), str(tmp_path / "ds"), "--ratios", "a,b,c"]) == 1
    assert not (tmp_path / "ds").exists()


def test_fewer_trials_than_splits(tmp_path):
    root = make_collection(tmp_path / "coll", (4, 4), seed=2)
    _fails("cannot fill 3 splits", root, tmp_path / "ds", RATIOS, label_source="ground_truth")
    root3 = make_collection(tmp_path / "coll3", (4, 4, 4), seed=2, partial=("trial_000",))
    # three trials, one partial: val and test need fully labelled trials of their own -> still fine
    build_splits(root3, tmp_path / "ok",
                 params=SplitParams(ratios=RATIOS, label_source="ground_truth", partial_trials=["trial_000"]))
    # two of three partial: one free trial cannot fill val and test
    _fails("cannot fill 3 splits", root3, tmp_path / "ds", RATIOS, label_source="ground_truth",
           partial_trials=["trial_000", "trial_001"])


def test_partial_trial_without_partial_masks(collection, tmp_path):
    _fails(r"trial_002 is listed in partial_trials but has no partial masks", collection, tmp_path / "ds", RATIOS,
           label_source="ground_truth", partial_trials=["trial_002"])
    _fails("no trial 'nope'", collection, tmp_path / "ds", RATIOS, label_source="ground_truth",
           partial_trials=["nope"])


def test_labels_missing_for_selected_frames(collection, tmp_path):
    root = tmp_path / "coll"
    shutil.copytree(collection, root)
    (root / "trials" / "trial_003" / "ground_truth" / "000005.png").unlink()
    _fails(r"000005.png: label missing for selected frame 5 of trial trial_003", root, tmp_path / "ds", RATIOS,
           label_source="ground_truth")
    # no propagated labels at all (the default source): says what to run
    _fails(r"has no label PNGs \(label_source labels\) \(run ctem propagate-labels\)", root, tmp_path / "ds",
           RATIOS)
    # a label of the wrong size or with values outside the class map names the file
    (root / "trials" / "trial_003" / "ground_truth" / "000005.png").write_bytes(
        (root / "trials" / "trial_003" / "ground_truth" / "000004.png").read_bytes())
    bad = root / "trials" / "trial_006" / "ground_truth" / "000002.png"
    Image.fromarray(np.full((40, 64), 9, np.uint8), mode="L").save(bad)
    _fails(r"000002.png: label values \[9\] are not in the class map", root, tmp_path / "ds", RATIOS,
           label_source="ground_truth")


def test_refuses_to_write_over_the_collection(collection, tmp_path):
    with pytest.raises(CtemError, match="must not be the collection"):
        build_splits(collection, collection / "trials" / "ds",
                     params=SplitParams(ratios=RATIOS, label_source="ground_truth"))
    with pytest.raises(CtemError, match="must not be the collection"):
        build_splits(collection, collection, params=SplitParams(ratios=RATIOS, label_source="ground_truth"),
                     overwrite=True)
    assert (collection / "trials" / "trial_000" / "recording.h5").is_file()


@pytest.mark.slow
def test_on_a_synthetic_yard(tmp_path):
    """The full path on ``ctem synth`` output (10 trials x 8 frames): ratios within 5 points, valid."""
    from ctem.synth.generate import SynthParams, synth_collection

    coll = synth_collection(tmp_path / "coll", params=SynthParams(trials=10, frames=8, height=45, width=80)).path
    rep = build_splits(coll, tmp_path / "ds", params=SplitParams(ratios=RATIOS, label_source="ground_truth"))
    total = sum(rep.images.values())
    for s, r in zip(SPLITS, RATIOS, strict=True):
        assert abs(rep.images[s] / total - r) <= 0.05
    assert validate_dataset(tmp_path / "ds") == []


def test_numeric_options_are_checked_finite_and_in_range_by_name(collection, tmp_path, capsys):
    """Each bad number is one clean error naming its parameter: the option on the command line, the field in
    the library; nothing is written."""
    out = tmp_path / "ds"
    for args, message in (
        (["--seed", "-1"], "--seed must be >= 0, got -1"),
        (["--ratios", "nan,0.5,0.5"], "--ratios must be a finite number, got nan"),
        (["--ratios", "0.5,0.5,inf"], "--ratios must be a finite number, got inf"),
        (["--min-translation", "nan"], "--min-translation must be a finite number, got nan"),
        (["--min-rotation", "-1"], "--min-rotation must be >= 0, got -1"),
        (["--max-similarity", "1.5"], "--max-similarity must be <= 1, got 1.5"),
        (["--label-source", "nope"], "--label-source must be one of labels, annotations, ground_truth"),
        (["--pack", "everything"], "--pack must be one of train, val, test, all"),
    ):
        capsys.readouterr()
        assert main(["build-splits", str(collection), str(out), *args]) == 1, args
        err = " ".join(capsys.readouterr().err.split())
        assert f"error: {message}" in err, (args, err)
        assert err.count("error:") == 1
    assert not out.exists()
    with pytest.raises(ParamError, match=r"^seed must be >= 0, got -1$") as info:
        SplitParams(seed=-1)
    assert info.value.param == "seed"
    with pytest.raises(ParamError, match=r"^max_similarity must be > 0, got 0$"):
        SplitParams(max_similarity=0.0)
    assert SplitParams(ratios=[0.5, 0.25, 0.25], pack=["val"]).ratios == (0.5, 0.25, 0.25)
