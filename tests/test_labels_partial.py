"""ctem make-partial: random partial labels of diverse shapes in definitive areas (issue 5)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image
from scipy import ndimage
from skimage.measure import regionprops

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.classes import ClassInfo, ClassMap, default_ctem
from ctem.io.labels import read_label, write_label
from ctem.io.layout import Collection, Trial
from ctem.io.schema import read_json
from ctem.labels.partial import (
    PartialParams,
    definitive_areas,
    draw_partial_figure,
    frame_rng,
    largest_margin,
    make_partial_collection,
    make_partial_mask,
    partial_figure_from_collection,
    pick_figure_frames,
)
from ctem.labels.shapes import KINDS, SHAPE_TYPES, random_shape, shape_stats
from ctem.stage import ParamError

CLASSES = default_ctem()
IGN = CLASSES.ignore_index
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
MARSSCAPES = SHARED_DATA / "marsscapes-sample"


# --- synthetic data -----------------------------------------------------------------------------------------
def terrain(rng: np.random.Generator, h: int = 96, w: int = 160, k: int = 4, cells=(3, 5), rocks: int = 3):
    """(h, w) uint8 label: smooth-noise regions of classes 0..k-1, unknown (255) where two classes nearly tie,
    a background band on top and a few rock ellipses."""
    f = np.stack([cv2.resize(rng.standard_normal(cells).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
                  for _ in range(k)])
    lab = f.argmax(0).astype(np.uint8)
    top2 = np.sort(f, axis=0)[-2:]
    lab[(top2[1] - top2[0]) < 0.02] = IGN
    lab[: int(h * rng.uniform(0.1, 0.25))] = 5
    for _ in range(rocks):
        cy, cx = int(rng.integers(h // 3, h)), int(rng.integers(0, w))
        cv2.ellipse(lab, (cx, cy), (int(rng.integers(4, 14)), int(rng.integers(3, 9))), float(rng.uniform(0, 180)),
                    0, 360, 4, -1)
    return lab


def two_region_label(h: int = 120, w: int = 200) -> np.ndarray:
    """Large soil area, a gravel strip, a small rock and an unknown patch: ample definitive area."""
    lab = np.zeros((h, w), np.uint8)
    lab[:, 140:] = 2
    lab[20:44, 30:54] = 4  # rock, definitive core at margin 4
    lab[80:100, 60:90] = IGN
    return lab


def exact_other_distance(label: np.ndarray) -> np.ndarray:
    """Independent reference (scipy): per pixel, the Euclidean distance to the nearest pixel of another value
    (another class or unknown), counting everything outside the frame as another value."""
    out = np.zeros(label.shape, np.float64)
    for v in np.unique(label):
        same = np.pad(label == v, 1, constant_values=False)
        d = ndimage.distance_transform_edt(same)[1:-1, 1:-1]
        out[label == v] = d[label == v]
    return out


def build_collection(root: Path, trials: dict[str, list[np.ndarray]], folder: str = "ground_truth",
                     confidences: dict[str, list[np.ndarray]] | None = None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    CLASSES.save(root / "classes.json")
    (root / "trials").mkdir(exist_ok=True)
    coll = Collection(root)
    for tid, labels in trials.items():
        t = Trial(coll, tid)
        t.dir.mkdir(parents=True, exist_ok=True)
        for i, lab in enumerate(labels):
            write_label(t.frame_path(folder, 3 * i + 1), lab)
            if confidences is not None:
                write_label(t.frame_path("confidence", 3 * i + 1), confidences[tid][i])
    return root


def tree_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- definitive areas ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("margin", [1, 3, 8, 12, 13, 20])  # up to 12 by disc erosion, beyond by distance transform
def test_definitive_area_lies_between_exact_erosions(margin):
    rng = np.random.default_rng(margin)
    lab = terrain(rng, 240, 320)
    d = definitive_areas(lab, CLASSES, margin)
    ref = exact_other_distance(lab)
    labelled = d != IGN
    assert np.array_equal(d[labelled], lab[labelled])  # never a different class
    # every definitive pixel is more than `margin` from other classes, unknown and outside the frame ...
    assert labelled.any() and ref[labelled].min() > margin
    # ... and every pixel at least margin + 1 from all of them is definitive (no more than 1 px lost)
    assert np.all(labelled[(ref >= margin + 1) & (lab != IGN)])


def test_margin_zero_keeps_every_labelled_pixel_and_largest_margin_is_exact():
    lab = two_region_label()
    assert np.array_equal(definitive_areas(lab, CLASSES, 0), lab)
    m = largest_margin(lab, CLASSES)
    assert (definitive_areas(lab, CLASSES, m) != IGN).any()
    assert not (definitive_areas(lab, CLASSES, m + 1) != IGN).any()
    widest = exact_other_distance(lab)[lab != IGN].max()  # the widest disc inside one class (scipy)
    assert widest - 1 <= m < widest


def test_small_regions_keep_their_core_large_ones_the_full_margin():
    """A far rock too small for the 8 px margin keeps the pixels half its inradius (at least min_margin) in from
    its edge; a rock thinner than min_margin, and the edges of everything, stay unlabelled."""
    yy, xx = np.mgrid[:200, :300]
    lab = np.zeros((200, 300), np.uint8)  # soil
    discs = {"small": (50, 60, 6.0), "big": (120, 200, 25.0), "tiny": (150, 60, 2.0)}
    for cy, cx, r in discs.values():
        lab[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = 4  # rock
    ref = exact_other_distance(lab)
    fixed = definitive_areas(lab, CLASSES, 8)
    adaptive = definitive_areas(lab, CLASSES, 8, min_margin=3)
    assert np.array_equal(definitive_areas(lab, CLASSES, 8, min_margin=8), fixed)
    near = {k: (yy - cy) ** 2 + (xx - cx) ** 2 <= (r + 1) ** 2 for k, (cy, cx, r) in discs.items()}
    assert not (fixed[near["small"]] == 4).any()  # the fixed margin erases the small rock ...
    core = near["small"] & (adaptive == 4)
    assert 5 <= core.sum() <= 30 and ref[core].min() > 3  # ... the adaptive one keeps its core, 3 px in
    assert not (adaptive[near["tiny"]] == 4).any()  # inradius under min_margin: nothing trusted
    big = near["big"] & (adaptive == 4)
    assert np.array_equal(big, near["big"] & (fixed == 4)) and ref[big].min() > 8  # large: the full margin
    soil = adaptive == 0
    assert np.array_equal(soil, fixed == 0)  # the soil around is large too
    labelled = adaptive != IGN
    assert np.array_equal(adaptive[labelled], lab[labelled])


def test_low_confidence_counts_as_unknown():
    lab = two_region_label()
    conf = np.full(lab.shape, 255, np.uint8)
    conf[:, 100:110] = 229  # 0.898 < 0.9
    d = definitive_areas(lab, CLASSES, 4, conf, 0.9)
    as_unknown = lab.copy()
    as_unknown[:, 100:110] = IGN
    assert np.array_equal(d, definitive_areas(as_unknown, CLASSES, 4))
    conf[:, 100:110] = 230  # 0.902 >= 0.9: back to normal
    assert np.array_equal(definitive_areas(lab, CLASSES, 4, conf, 0.9), definitive_areas(lab, CLASSES, 4))
    # the float form [0, 1] gives the same
    assert np.array_equal(definitive_areas(lab, CLASSES, 4, conf / 255.0, 0.9), definitive_areas(lab, CLASSES, 4))


# --- one frame ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("margin, min_margin", [(4, 4), (6, 3)])  # fixed; adaptive (no pixel within min_margin)
def test_labelled_pixels_equal_full_label_and_respect_margin_over_many_seeds(margin, min_margin):
    rng = np.random.default_rng(0)
    params = PartialParams(coverage=(0.05, 0.30), margin=margin, min_margin=min_margin)
    bound = min(margin, min_margin)
    n_labelled = 0
    for seed in range(40):
        lab = terrain(rng)
        smooth = cv2.resize(rng.standard_normal((4, 6)).astype(np.float32), lab.shape[::-1],
                            interpolation=cv2.INTER_CUBIC)
        conf = np.clip(0.95 + 0.06 * smooth, 0, 1)  # smooth, about a fifth below 0.9
        confidence = conf if seed % 2 else None
        mask, rep = make_partial_mask(lab, confidence, CLASSES, np.random.default_rng(seed), params)
        on = mask != IGN
        n_labelled += int(on.sum())
        assert np.array_equal(mask[on], lab[on]), f"seed {seed}: partial label differs from the full label"
        seen = lab.copy()
        if confidence is not None:
            assert not on.any() or conf[on].min() >= 0.9 - 1e-6
            seen[conf < 0.9] = IGN
        ref = exact_other_distance(seen)
        if on.any():
            assert ref[on].min() > bound, f"seed {seed}: labelled pixel within the margin"
            rows, cols = np.nonzero(on)
            assert rows.min() >= bound and cols.min() >= bound
            assert rows.max() <= lab.shape[0] - bound - 1 and cols.max() <= lab.shape[1] - bound - 1
        # the report matches the mask
        assert rep["coverage"] == pytest.approx(on.mean(), abs=1e-6)
        counts = np.bincount(mask[on], minlength=256)
        assert rep["classes"] == {str(c): int(counts[c]) for c in range(256) if counts[c]}
        assert sum(s["area"] for s in rep["shapes"]) == on.sum()
    assert n_labelled > 10000


def test_coverage_within_bounds():
    lab = two_region_label(240, 320)
    for lo, hi in [(0.05, 0.30), (0.10, 0.12), (0.2, 0.2)]:
        covs = []
        for seed in range(15):
            mask, rep = make_partial_mask(lab, None, CLASSES, np.random.default_rng(seed),
                                          PartialParams(coverage=(lo, hi), margin=4))
            cov = float(np.mean(mask != IGN))
            assert lo - 1e-9 <= cov <= hi + 1e-9, (lo, hi, seed, cov)
            assert not rep["below_coverage"]
            covs.append(cov)
        if hi - lo > 0.1:
            assert np.ptp(covs) > 0.05  # coverage is drawn across the range, not fixed
    # too little definitive area for the lower bound: stays below, flagged, never above the upper bound
    small = np.full((120, 200), IGN, np.uint8)
    small[10:40, 10:40] = 0
    mask, rep = make_partial_mask(small, None, CLASSES, np.random.default_rng(0), PartialParams(margin=4))
    assert 0 < np.mean(mask != IGN) < 0.05 and rep["below_coverage"]


def test_all_shape_types_occur_and_solidity_separates_concave_from_convex():
    lab = np.zeros((240, 320), np.uint8)  # one class: shapes are clipped by the border only
    solid: dict[str, list[float]] = {}
    types = set()
    for seed in range(40):
        _, rep = make_partial_mask(lab, None, CLASSES, np.random.default_rng(seed), PartialParams(margin=2))
        for s in rep["shapes"]:
            types.add(s["type"])
            if s["area"] >= 60:
                solid.setdefault(s["kind"], []).append(s["solidity"])
    assert types == set(SHAPE_TYPES)
    assert set(solid) == {k for ks in KINDS.values() for k in ks}
    med = {k: float(np.median(v)) for k, v in solid.items()}
    convex = [med["polygon-convex"], med["ellipse"], med["rectangle"]]
    assert min(convex) > 0.9
    for kind in ("polygon-concave", "stroke-curve", "stroke-scribble"):
        assert med[kind] < min(convex) - 0.2, (kind, med)
    assert med["blob"] < min(convex)


def test_shape_stats_match_skimage():
    rng = np.random.default_rng(5)
    for k in range(60):
        shape = random_shape(rng, SHAPE_TYPES[k % len(SHAPE_TYPES)], float(rng.uniform(50, 4000)))
        assert shape.mask[shape.anchor]
        area, solidity, ecc = shape_stats(shape.mask)
        props = regionprops(shape.mask.astype(np.uint8))[0]
        assert area == props.area
        assert ecc == pytest.approx(props.eccentricity, abs=1e-9)
        assert solidity == pytest.approx(props.solidity, abs=0.03)  # skimage's hull uses pixel corners


def test_requested_area_is_met_for_exact_shapes():
    rng = np.random.default_rng(2)
    for shape_type in ("ellipse", "rectangle", "polygon"):
        for area in (80.0, 900.0, 20000.0):
            got = shape_stats(random_shape(rng, shape_type, area).mask)[0]
            assert 0.85 * area <= got <= 1.3 * area, (shape_type, area, got)


def test_per_class_gives_every_definitive_class_a_shape():
    rng = np.random.default_rng(1)
    missed_without = 0
    for seed in range(25):
        lab = terrain(rng, k=4, rocks=2)
        d = definitive_areas(lab, CLASSES, 3)
        present = {int(c) for c in np.unique(d) if c != IGN}
        params = PartialParams(coverage=(0.05, 0.10), margin=3, per_class=True)
        mask, rep = make_partial_mask(lab, None, CLASSES, np.random.default_rng(seed), params)
        assert {int(c) for c in np.unique(mask) if c != IGN} == present
        assert {s["class"] for s in rep["shapes"]} == present
        plain, _ = make_partial_mask(lab, None, CLASSES, np.random.default_rng(seed),
                                     PartialParams(coverage=(0.05, 0.10), margin=3))
        missed_without += len(present - {int(c) for c in np.unique(plain) if c != IGN})
    assert missed_without > 0  # without the option rare classes do get starved: the guarantee matters


def test_frame_without_definitive_area_is_empty_with_warning():
    lab = (np.indices((60, 80)).sum(axis=0) % 2).astype(np.uint8)  # checkerboard: every pixel on an edge
    mask, rep = make_partial_mask(lab, None, CLASSES, np.random.default_rng(0), PartialParams(margin=2))
    assert mask.shape == lab.shape and np.all(mask == IGN)
    assert "no definitive area" in rep["warning"] and rep["shapes"] == [] and rep["coverage"] == 0
    all_unknown = np.full((60, 80), IGN, np.uint8)
    mask, rep = make_partial_mask(all_unknown, None, CLASSES, np.random.default_rng(0))
    assert np.all(mask == IGN) and "warning" in rep


def test_frame_rng_depends_on_seed_trial_and_frame_only():
    a = frame_rng(3, "t01", 7).integers(0, 2**62, 4)
    assert np.array_equal(a, frame_rng(3, "t01", 7).integers(0, 2**62, 4))
    for other in (frame_rng(4, "t01", 7), frame_rng(3, "t02", 7), frame_rng(3, "t01", 8)):
        assert not np.array_equal(a, other.integers(0, 2**62, 4))


@pytest.mark.skipif(not MARSSCAPES.is_dir(), reason="real data excerpts (../shared/data/marsscapes-sample) absent")
def test_real_marsscapes_labels():
    """Real Mars label maps (their own 8-class map, 255 = stitching gaps): every invariant holds."""
    names = ["soil", "bedrock", "gravel", "sand", "big rock", "steep slope", "sky", "unknown"]
    classes = ClassMap(tuple(ClassInfo(i, n, (30 * i, 255 - 30 * i, 100)) for i, n in enumerate(names)), 255)
    params = PartialParams(margin=8, min_margin=8, per_class=True)  # the fixed margin: every pixel more than 8 px in
    for k, name in enumerate(["127_1", "344_1"]):
        lab = read_label(MARSSCAPES / "labels" / f"{name}.png", classes=classes)
        mask, rep = make_partial_mask(lab, None, classes, frame_rng(0, "marsscapes", k), params)
        on = mask != IGN
        assert np.array_equal(mask[on], lab[on])
        assert exact_other_distance(lab)[on].min() > 8
        assert 0.05 <= on.mean() <= 0.30 and not rep["below_coverage"]
        d = definitive_areas(lab, classes, 8)
        assert {int(c) for c in np.unique(mask[on])} == {int(c) for c in np.unique(d) if c != IGN}


# --- collections -----------------------------------------------------------------------------------------------
def _three_trials(tmp_path: Path, name: str = "c") -> Path:
    rng = np.random.default_rng(11)
    return build_collection(tmp_path / name, {t: [terrain(rng) for _ in range(4)] for t in ("t1", "t2", "t3")})


def test_collection_outputs_schema_and_determinism(tmp_path):
    a = _three_trials(tmp_path, "a")
    b = _three_trials(tmp_path, "b")
    rep = make_partial_collection(a, params=PartialParams(source="ground_truth", margin=3, seed=5))
    assert [t.trial for t in rep.trials] == ["t1", "t2", "t3"]
    # other order of work and a subset of trials: the same bytes
    make_partial_collection(b, params=PartialParams(source="ground_truth", margin=3, seed=5), trials=["t3", "t1"])
    make_partial_collection(b, params=PartialParams(source="ground_truth", margin=3, seed=5), trials=["t2"])
    for t in ("t1", "t2", "t3"):
        ta, tb = a / "trials" / t, b / "trials" / t
        assert tree_bytes(ta / "partial") == tree_bytes(tb / "partial")
        assert (ta / "partial.json").read_bytes() == (tb / "partial.json").read_bytes()
    # another seed: other shapes
    make_partial_collection(b, params=PartialParams(source="ground_truth", margin=3, seed=6), overwrite=True)
    assert tree_bytes(a / "trials/t1/partial") != tree_bytes(b / "trials/t1/partial")

    t1 = Trial(Collection(a), "t1")
    assert t1.frames_in("partial") == t1.frames_in("ground_truth") == [1, 4, 7, 10]
    report = read_json(t1.dir / "partial.json", "partial")
    assert report["params"] == {"coverage": [0.05, 0.3], "margin": 3, "min_margin": 3, "shapes": list(SHAPE_TYPES),
                                "per_class": False, "seed": 5, "confidence_threshold": None}
    for fr in report["frames"]:
        part = read_label(t1.frame_path("partial", fr["frame"]))
        full = read_label(t1.frame_path("ground_truth", fr["frame"]))
        on = part != IGN
        assert np.array_equal(part[on], full[on])
        assert fr["coverage"] == pytest.approx(on.mean(), abs=1e-6)
    kinds = report["shape_stats"]
    assert sum(v["count"] for v in kinds.values()) == report["summary"]["shapes"]
    assert not list((a / "trials" / "t1").glob(".*tmp*"))  # no temporary leftovers


def test_propagated_labels_use_confidence(tmp_path):
    rng = np.random.default_rng(4)
    labels = [two_region_label() for _ in range(3)]
    confs = []
    for _ in labels:
        c = np.full((120, 200), 255, np.uint8)
        c[:, : int(rng.integers(40, 120))] = 100  # the left part is uncertain
        confs.append(c)
    root = build_collection(tmp_path / "c", {"t1": labels}, folder="labels", confidences={"t1": confs})
    make_partial_collection(root, params=PartialParams(source="labels", margin=4, confidence_threshold=0.9))
    t = Trial(Collection(root), "t1")
    report = read_json(t.dir / "partial.json", "partial")
    assert report["params"]["confidence_threshold"] == 0.9
    for i, c in zip(t.frames_in("labels"), confs, strict=True):
        part = read_label(t.frame_path("partial", i))
        on = part != IGN
        assert on.any() and c[on].min() == 255
        seen = labels[0].copy()
        seen[c < 230] = IGN
        assert exact_other_distance(seen)[on].min() > 4


def test_empty_frame_warns_and_others_are_written(tmp_path, caplog):
    good = two_region_label()
    bad = (np.indices(good.shape).sum(axis=0) % 2).astype(np.uint8)
    root = build_collection(tmp_path / "c", {"t1": [good, bad, good]})
    with caplog.at_level(logging.WARNING, logger="ctem"):
        make_partial_collection(root, params=PartialParams(source="ground_truth", margin=4))
    err = " ".join(r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert "trial t1 frame 000004" in err and "no definitive area" in err
    t = Trial(Collection(root), "t1")
    assert np.all(read_label(t.frame_path("partial", 4)) == IGN)
    assert (read_label(t.frame_path("partial", 1)) != IGN).any()
    report = read_json(t.dir / "partial.json", "partial")
    assert report["summary"]["frames_without_definitive_area"] == 1
    assert "warning" in report["frames"][1] and "warning" not in report["frames"][0]


def test_margin_too_large_for_a_whole_trial(tmp_path, capsys):
    root = build_collection(tmp_path / "c", {"t1": [two_region_label()] * 2})
    code = main(["make-partial", str(root), "--source", "ground_truth", "--margin", "300",
                 "--min-margin", "300"])  # a fixed margin: a small region does not keep its core
    err = " ".join(capsys.readouterr().err.split())
    assert code == 1
    assert "trial t1" in err and "no definitive area in any of its 2 frames" in err
    assert f"largest margin any frame allows is {largest_margin(two_region_label(), CLASSES)} px" in err
    assert not (root / "trials/t1/partial").exists() and not (root / "trials/t1/partial.json").exists()


def test_bad_label_values_name_the_trial_and_file(tmp_path):
    lab = two_region_label()
    lab[5, 5] = 9  # not a class id
    root = build_collection(tmp_path / "c", {"t1": [two_region_label()], "t2": [lab]})
    with pytest.raises(CtemError) as e:
        make_partial_collection(root, params=PartialParams(source="ground_truth", margin=4))
    msg = str(e.value)
    assert "trial t2" in msg and "000001.png" in msg and "[9]" in msg and "1 written" in msg
    assert (root / "trials/t1/partial.json").is_file()  # the good trial is written
    assert not (root / "trials/t2/partial").exists()


def test_missing_source_folder(tmp_path, capsys):
    root = build_collection(tmp_path / "c", {"t1": [two_region_label()], "t2": [two_region_label()]})
    (root / "trials" / "t3").mkdir()
    # named explicitly: an error naming the trial
    assert main(["make-partial", str(root), "--trial", "t3", "--source", "ground_truth"]) == 1
    assert "trial t3: no ground_truth/ folder" in " ".join(capsys.readouterr().err.split())
    # all trials: the one without labels is skipped with a warning
    assert main(["make-partial", str(root), "--source", "ground_truth", "--margin", "4"]) == 0
    assert "skipped 1 trial(s) without a ground_truth/ folder: t3" in " ".join(capsys.readouterr().err.split())
    # no trial has the folder at all
    assert main(["make-partial", str(root), "--source", "annotations"]) == 1
    assert "no trial has a annotations/ folder" in " ".join(capsys.readouterr().err.split())
    # propagated labels need their confidence
    write_label(Trial(Collection(root), "t3").frame_path("labels", 0), two_region_label())
    assert main(["make-partial", str(root), "--trial", "t3"]) == 1
    assert "trial t3: propagated labels without a confidence/ folder" in " ".join(capsys.readouterr().err.split())


def test_cli_options_and_overwrite(tmp_path, capsys):
    root = _three_trials(tmp_path)
    args = ["make-partial", str(root), "--trial", "t2", "--source", "ground_truth", "--coverage", "0.1:0.2",
            "--margin", "3", "--shapes", "ellipse,stroke", "--per-class", "--seed", "9"]
    assert main(args) == 0
    assert "t2" in " ".join(capsys.readouterr().err.split())
    t2 = root / "trials" / "t2"
    report = json.loads((t2 / "partial.json").read_text())
    assert report["params"]["shapes"] == ["ellipse", "stroke"] and report["params"]["per_class"] is True
    assert {s["type"] for f in report["frames"] for s in f["shapes"]} <= {"ellipse", "stroke"}
    assert not (root / "trials/t1/partial").exists()
    before = tree_bytes(t2)
    assert main(args) == 1  # exists: refused, nothing touched
    assert "already exists; pass --overwrite" in " ".join(capsys.readouterr().err.split())
    assert tree_bytes(t2) == before
    assert main([*args, "--overwrite"]) == 0
    assert tree_bytes(t2) == before  # same seed, same bytes
    for bad, text in [(["--coverage", "0.3:0.1"], "--coverage"), (["--coverage", "lots"], "--coverage"),
                      (["--shapes", "polygon,heart"], "heart"), (["--margin", "-1"], "--margin"),
                      (["--min-margin", "0"], "--min-margin must be >= 1"),
                      (["--confidence-threshold", "1.5"], "--confidence-threshold"), (["--seed", "-2"], "--seed"),
                      (["--confidence-threshold", "nan"], "--confidence-threshold"), (["--coverage", "nan:0.2"],
                                                                                      "--coverage"),
                      (["--source", "partial"], "--source")]:
        assert main([*args[:2], "--source", "ground_truth", "--overwrite", *bad]) == 1
        assert text in " ".join(capsys.readouterr().err.split())


def test_bad_parameters_name_the_parameter():
    for kw, name in [({"coverage": (0.3, 0.1)}, "coverage"), ({"coverage": (0.1, float("nan"))}, "coverage"),
                     ({"margin": -1}, "margin"), ({"margin": 2.5}, "margin"), ({"shapes": ()}, "shapes"),
                     ({"shapes": ("heart",)}, "shapes"), ({"seed": -2}, "seed"), ({"source": "partial"}, "source"),
                     ({"confidence_threshold": float("nan")}, "confidence_threshold")]:
        with pytest.raises(ParamError) as e:
            PartialParams(**kw)
        assert e.value.param == name and str(e.value).startswith(f"{name} ") and "--" not in str(e.value)
    with pytest.raises(ParamError, match="^seed "):
        frame_rng(-1, "t1", 0)
    assert PartialParams(margin=3.0).margin == 3 and PartialParams().source == "labels"


# --- the figure -------------------------------------------------------------------------------------------------
def test_partial_figure(tmp_path):
    rng = np.random.default_rng(3)
    labels = [terrain(rng) for _ in range(2)]
    root = build_collection(tmp_path / "c", {"t1": labels})
    make_partial_collection(root, params=PartialParams(source="ground_truth", margin=3))
    frames = pick_figure_frames(root, "t1", n=2)
    assert len(frames) == 2 and set(frames) <= {1, 4}
    images = {i: rng.integers(0, 256, (96, 160, 3), dtype=np.uint8) for i in frames}
    out = partial_figure_from_collection(root, "t1", images, tmp_path / "fig7.png")
    pic = np.asarray(Image.open(out).convert("RGB"))
    assert pic.shape[1] > pic.shape[0] > 300
    # the rock colour appears (full label panels) and the unlabelled grey (partial panels)
    rock = np.array(CLASSES.classes[4].color)
    assert np.any(np.all(pic == rock, axis=-1)) and np.any(np.all(pic == 200, axis=-1))
    with pytest.raises(CtemError, match="do not match"):
        draw_partial_figure(tmp_path / "bad.png", [images[frames[0]]], [labels[0][:50]], [labels[0]], CLASSES)
