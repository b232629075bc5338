"""build-splits on image-only trials (``ctem import-images``): synthetic image sets of mixed sizes, mixed with
recorded trials, the label-source fallback to annotations/, partial image-only trials, validation, a 1-epoch
benchmark / training on the result, and the real MarsScapes panoramas tiled with the class map of issue 4."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from splits_fixtures import make_collection

from ctem.cli import main
from ctem.console import is_quiet, set_quiet
from ctem.errors import CtemError
from ctem.io.classes import default_ctem
from ctem.io.importers.images import import_images
from ctem.io.importers.params import ImportImagesParams
from ctem.io.labels import read_label, read_rgb, write_label, write_rgb
from ctem.io.layout import Collection, frame_name
from ctem.io.schema import read_json
from ctem.seg.benchmark import BenchmarkConfig, benchmark_models
from ctem.seg.data import EvalSet, collate_eval, open_dataset
from ctem.seg.metrics import evaluate
from ctem.seg.train import TrainConfig, train
from ctem.splits import SplitParams, build_splits, validate_dataset

C = default_ctem()
MARS = Path(__file__).resolve().parents[2] / "shared" / "data" / "marsscapes-sample"
MARS_MAP = {
    "version": 1,
    "name": "MarsScapes",
    "source_ids": {"0": "soil", "1": "bedrock", "2": "gravel", "3": "sand", "4": "big rock", "5": "steep slope",
                   "6": "sky", "7": "unknown"},
    "map": {"soil": "soil", "sand": "soil", "bedrock": "bedrock", "gravel": "gravel", "big rock": "rock",
            "sky": "background", "steep slope": None, "unknown": None},
}
#: image-only trials: the (H, W) of each image; sizes differ within and across trials
IMAGE_SETS = {
    "set_a": [(36, 52), (36, 52), (44, 60), (30, 70)],
    "set_b": [(50, 40), (50, 40), (42, 66)],
    "set_c": [(40, 64), (48, 48), (34, 58)],
}
DUPLICATES = {"set_a": 1, "set_b": 1, "set_c": 0}  # image 1 repeats image 0 with a little noise


def _scene(rng: np.random.Generator, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """A random Voronoi label map (H, W) and its textured image (H, W, 3)."""
    n = int(rng.integers(3, 7))
    ys, xs, cls = rng.uniform(0, h, n), rng.uniform(0, w, n), rng.integers(0, C.num_classes, n)
    yy, xx = np.mgrid[0:h, 0:w]
    label = cls[np.argmin((yy[None] - ys[:, None, None]) ** 2 + (xx[None] - xs[:, None, None]) ** 2, axis=0)]
    label = label.astype(np.uint8)
    img = C.colors()[label].astype(np.float64) + rng.normal(0, 30.0, (h, w, 3))
    return np.clip(img, 0, 255).astype(np.uint8), label


def _write_image_set(src: Path, sizes: list[tuple[int, int]], duplicate: bool, seed: int) -> None:
    """SRC/images/img_<k>.png and SRC/labels/img_<k>.png (CTEM ids, a few unlabelled pixels)."""
    rng = np.random.default_rng(seed)
    prev = None
    for k, (h, w) in enumerate(sizes):
        if duplicate and k == 1:
            img = np.clip(prev[0] + rng.normal(0, 1.0, prev[0].shape), 0, 255).astype(np.uint8)
            label = prev[1]
        else:
            img, label = _scene(rng, h, w)
            label[: 2, : 3] = C.ignore_index
        write_rgb(src / "images" / f"img_{k}.png", img)
        write_label(src / "labels" / f"img_{k}.png", label)
        prev = (img, label)


def _import_sets(root: Path, work: Path) -> None:
    for i, (name, sizes) in enumerate(IMAGE_SETS.items()):
        src = work / f"src_{name}"
        _write_image_set(src, sizes, bool(DUPLICATES[name]), seed=100 + i)
        import_images(src, root, name)


@pytest.fixture(scope="module")
def image_collection(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("image_only")
    _import_sets(work / "coll", work)
    return work / "coll"


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> tuple[Path, Path, object]:
    """3 recorded trials (40x64, ground_truth on every frame) + the 3 image-only sets; built with
    --label-source ground_truth, which the image-only trials lack."""
    work = tmp_path_factory.mktemp("mixed")
    root = make_collection(work / "coll", (6, 5, 6), seed=7, folders=("ground_truth",))
    _import_sets(root, work)
    out = work / "ds"
    report = build_splits(root, out, params=SplitParams(label_source="ground_truth", seed=0))
    return root, out, report


def _samples(ds: Path) -> list[dict]:
    return json.loads((ds / "splits.json").read_text())["samples"]


def test_image_only_trials_build_thinned_by_similarity_with_labels_from_annotations(image_collection, tmp_path):
    out = tmp_path / "ds"
    report = build_splits(image_collection, out, params=SplitParams(seed=0))  # labels: image-only trials have none
    assert validate_dataset(out) == []
    rows = {r["trial"]: r for r in report.trial_rows}
    assert set(rows) == set(IMAGE_SETS)
    for name, sizes in IMAGE_SETS.items():
        r = rows[name]
        assert (r["source"], r["label_source"], r["thinning"]) == ("images", "annotations", "similarity")
        assert r["frames"] == r["candidates"] == len(sizes) and r["dropped_still"] == 0
        assert r["dropped_similar"] == DUPLICATES[name] and r["kept"] == len(sizes) - DUPLICATES[name]
    assert sorted(t for ts in report.trials.values() for t in ts) == sorted(IMAGE_SETS)
    assert all(report.trials[s] for s in ("train", "val", "test"))
    coll = Collection.open(image_collection)
    samples = _samples(out)
    kept = {(s["trial"], s["frame"]) for s in samples}
    assert ("set_a", 1) not in kept and ("set_b", 1) not in kept  # the near-duplicates are gone
    shapes = set()
    counts = {s: np.zeros(C.num_classes, np.int64) for s in ("train", "val", "test")}
    for s in samples:
        t = coll.trial(s["trial"])
        src_img = read_rgb(t.frame_path("images", s["frame"]))
        src_lab = read_label(t.frame_path("annotations", s["frame"]))
        assert np.array_equal(read_rgb(out / s["image"]), src_img)
        assert np.array_equal(read_label(out / s["annotation"]), src_lab)
        assert s["source_image"] == f"trials/{s['trial']}/images/{frame_name(s['frame'])}.png"
        assert s["source_label"] == f"trials/{s['trial']}/annotations/{frame_name(s['frame'])}.png"
        shapes.add(src_img.shape[:2])
        lab = src_lab[src_lab != 255]
        counts[s["split"]] += np.bincount(lab, minlength=C.num_classes)
    assert len(shapes) >= 6  # images of many sizes in one dataset
    stats = read_json(out / "stats.json", "stats")
    for split, c in counts.items():
        assert stats["splits"][split]["class_pixels"] == c.tolist()


def test_pack_of_mixed_sizes_and_trial_without_annotations_are_clear_errors(image_collection, tmp_path):
    import shutil

    with pytest.raises(CtemError, match=r"pack train: a pack needs one image size per split, split train has "
                                        r"\d sizes \(set_\w_\d{6} is \d+x\d+"):
        build_splits(image_collection, tmp_path / "ds", params=SplitParams(seed=0, pack=("all",)))
    assert not (tmp_path / "ds").exists()
    root = tmp_path / "coll"
    shutil.copytree(image_collection, root)
    shutil.rmtree(root / "trials" / "set_b" / "annotations")
    with pytest.raises(CtemError, match=r"set_b/annotations: image-only trial set_b has no label PNGs"):
        build_splits(root, tmp_path / "ds", params=SplitParams(seed=0))
    assert not (tmp_path / "ds").exists()


def test_partial_image_only_trial_trains_on_its_masks_with_the_annotation_as_full_label(image_collection,
                                                                                        tmp_path):
    import shutil

    root = tmp_path / "coll"
    shutil.copytree(image_collection, root)
    extra = tmp_path / "src_set_d"
    _write_image_set(extra, [(38, 50), (46, 62), (40, 40)], False, seed=9)
    import_images(extra, root, "set_d")
    t = Collection.open(root).trial("set_d")
    for f in t.frames_in("annotations"):
        lab = read_label(t.frame_path("annotations", f))
        mask = np.full_like(lab, 255)
        mask[:, : lab.shape[1] // 2] = lab[:, : lab.shape[1] // 2]
        write_label(t.frame_path("partial", f), mask)
    out = tmp_path / "ds"
    report = build_splits(root, out, params=SplitParams(partial_trials=["set_d"], seed=0))
    assert validate_dataset(out) == []
    assert "set_d" in report.trials["train"]
    rows = [s for s in _samples(out) if s["trial"] == "set_d"]
    assert len(rows) == 3
    for s in rows:
        assert s["kind"] == "partial" and s["split"] == "train"
        assert np.array_equal(read_label(out / s["annotation"]), read_label(t.frame_path("partial", s["frame"])))
        assert np.array_equal(read_label(out / s["full_annotation"]),
                              read_label(t.frame_path("annotations", s["frame"])))


def test_mixed_collection_builds_and_validates(mixed, capsys):
    root, out, report = mixed
    assert validate_dataset(out) == []
    rows = {r["trial"]: r for r in report.trial_rows}
    for tid in ("trial_000", "trial_001", "trial_002"):
        assert (rows[tid]["source"], rows[tid]["label_source"], rows[tid]["thinning"]) == (
            "recording", "ground_truth", "poses+similarity")
    for name in IMAGE_SETS:
        assert (rows[name]["source"], rows[name]["label_source"]) == ("images", "annotations")
    samples = _samples(out)
    assert {s["trial"] for s in samples} == set(rows)
    rec = [s for s in samples if s["trial"].startswith("trial_")]
    assert rec and all(re.fullmatch(r"trials/trial_00\d/recording\.h5#\d+", s["source_image"]) for s in rec)
    assert all(s["source_label"].split("/")[2] == "ground_truth" for s in rec)
    # the printed summary says which trials had no poses and where their labels came from
    was = is_quiet()
    try:
        assert main(["build-splits", str(root), str(out), "--label-source", "ground_truth", "--seed", "0",
                     "--overwrite"]) == 0
    finally:
        set_quiet(was)
    text = " ".join(capsys.readouterr().err.split())
    assert "3 image-only trial(s) (set_a, set_b, set_c): no poses, thinned by image similarity only" in text
    assert "full labels of set_a, set_b, set_c from annotations/ (they have no ground_truth/" in text


def test_benchmark_and_evaluation_at_native_sizes_on_the_mixed_dataset(mixed, tmp_path):
    _, out, _ = mixed
    cfg = BenchmarkConfig(models=("dabnet-lite",), epochs=1, size=(32, 48), batch_size=4, workers=0, threads=1,
                          profile_size=(32, 48), profile_threads=1, fps_warmup=1, fps_repeats=2,
                          fresh_process=False, overlays=3)
    result = benchmark_models(out, tmp_path / "bench", config=cfg)
    (row,) = result.runs
    stats = read_json(out / "stats.json", "stats")
    # every labelled test pixel is scored, at each label's own size (sizes differ within the split)
    assert sum(map(sum, row["confusion"])) == stats["splits"]["test"]["labelled_pixels"]
    assert np.isfinite(row["final_loss"]) and 0.0 <= row["miou"] <= 1.0
    assert (tmp_path / "bench" / "predictions_dabnet-lite.png").is_file()
    # the same through train() with validation on the (mixed-size) val split, batched
    ds = open_dataset(out)
    res = train(out, tmp_path / "run", config=TrainConfig(epochs=1, batch_size=4, workers=0, threads=1,
                                                          size=(32, 48), eval_batch_size=3))
    assert res.history[-1]["val_miou"] is not None
    items = [(s.image, s.annotation) for s in ds.split("val")]
    loader = torch.utils.data.DataLoader(EvalSet(items, (32, 48), ds.classes), batch_size=3,
                                         collate_fn=collate_eval)
    cm, _ = evaluate(res.model, loader, ds.classes.num_classes)
    assert cm.sum() == stats["splits"]["val"]["labelled_pixels"]


def test_marsscapes_tiles_go_through_build_splits_and_training(tmp_path):
    if not MARS.is_dir():
        pytest.skip(f"real data not available: {MARS} is absent (a clone without ../shared)")
    cmap = tmp_path / "marsscapes_to_ctem.json"
    cmap.write_text(json.dumps(MARS_MAP))
    root = tmp_path / "coll"
    names = sorted(p.name for p in (MARS / "images").iterdir())[:8]  # the first 8 of 43 keep the test short
    for name in names:  # one trial per panorama (its tiles overlap, so they must stay in one split)
        src = tmp_path / "src" / Path(name).stem
        for sub in ("images", "labels"):
            (src / sub).mkdir(parents=True)
            (src / sub / name).symlink_to(MARS / sub / name)
        import_images(src, root, f"mars_{Path(name).stem}", class_map=cmap, params=ImportImagesParams(tile=(256, 256)))
    out = tmp_path / "ds"
    report = build_splits(root, out, params=SplitParams(label_source="annotations", seed=0))
    assert validate_dataset(out) == []
    assert all(r["source"] == "images" and r["dropped_still"] == 0 for r in report.trial_rows)
    samples = _samples(out)
    assert len({s["trial"] for s in samples}) == len(names) == 8 and len(samples) > 100
    # labels are the class map's: soil, bedrock, gravel, rock, background present; 255 for slope/unknown/gaps
    stats = read_json(out / "stats.json", "stats")
    px = np.sum([stats["splits"][s]["class_pixels"] for s in ("train", "val", "test")], axis=0)
    for name in ("soil", "bedrock", "gravel", "rock", "background"):
        assert px[C.id_of(name)] > 0, name
    res = train(out, tmp_path / "run", config=TrainConfig(model="dabnet-lite", epochs=1, batch_size=8, workers=0,
                                                          threads=1, size=(64, 64), validate=True, eval_batch_size=8))
    assert res.history[-1]["images"] == stats["splits"]["train"]["images"]
    assert np.isfinite(res.history[-1]["loss"]) and res.history[-1]["val_miou"] is not None
