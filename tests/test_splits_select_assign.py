"""Frame selection (pose and similarity thinning), the block SSIM, and trial-to-split assignment."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from ctem.errors import CtemError
from ctem.geometry.se3 import make
from ctem.splits.assign import SPLITS, Unit, assign_trials
from ctem.splits.select import rotation_angle_deg, select_frames
from ctem.splits.similarity import BLOCK, C1, C2, similarity, similarity_matrix, thumbnail

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def _rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _poses(xs, yaws=None) -> np.ndarray:
    yaws = np.zeros(len(xs)) if yaws is None else yaws
    return np.stack([make(_rot_z(y), np.array([x, 0.0, 0.0])) for x, y in zip(xs, yaws, strict=True)])


def _block_ssim_loop(a: np.ndarray, b: np.ndarray) -> float:
    """The block SSIM written out block by block (independent of the vectorised code)."""
    vals = []
    for r in range(0, a.shape[0], BLOCK):
        for c in range(0, a.shape[1], BLOCK):
            x, y = a[r : r + BLOCK, c : c + BLOCK].ravel(), b[r : r + BLOCK, c : c + BLOCK].ravel()
            mx, my = x.mean(), y.mean()
            vx, vy = x.var(), y.var()
            cov = ((x - mx) * (y - my)).mean()
            vals.append((2 * mx * my + C1) * (2 * cov + C2) / ((mx * mx + my * my + C1) * (vx + vy + C2)))
    return float(np.mean(vals))


def test_block_ssim_matches_a_loop_and_behaves():
    rng = np.random.default_rng(0)
    imgs = rng.integers(0, 256, (5, 90, 160, 3), dtype=np.uint8)
    th = np.stack([thumbnail(im) for im in imgs])
    assert th.shape == (5, 48, 64) and th.min() >= 0 and th.max() <= 1
    m = similarity_matrix(th[:2], th)
    for i in range(2):
        for j in range(5):
            assert m[i, j] == pytest.approx(_block_ssim_loop(th[i], th[j]), abs=1e-6)
    assert similarity(th[0], th[0]) == pytest.approx(1.0)
    noisy = np.clip(imgs[0] + rng.normal(0, 2, imgs[0].shape), 0, 255).astype(np.uint8)
    assert similarity(th[0], thumbnail(noisy)) > 0.95  # the same view with sensor noise: a near-duplicate
    assert similarity(th[0], th[1]) < 0.5  # unrelated images


def test_rotation_angle():
    assert rotation_angle_deg(_rot_z(10), _rot_z(-25)) == pytest.approx(35.0)
    assert rotation_angle_deg(np.eye(3), np.eye(3)) == pytest.approx(0.0)


def _random_thumbs(n, seed=1):
    rng = np.random.default_rng(seed)
    return {i: rng.uniform(0, 1, (48, 64)) for i in range(n)}


def test_pose_thinning_translation_and_rotation():
    xs = [0, 0.03, 0.06, 0.09, 0.12, 0.12, 0.12, 0.2]
    th = _random_thumbs(len(xs))
    sel = select_frames(list(range(len(xs))), _poses(xs), th.__getitem__, 0.05, 3.0, 0.95)
    assert sel.kept == [0, 2, 4, 7]  # by hand: 0.06, 0.12 and 0.2 m are >= 5 cm from the last kept frame
    assert sel.dropped_still == [1, 3, 5, 6] and sel.dropped_similar == []
    yaws = [0, 2, 4, 6, 9]
    sel = select_frames(list(range(5)), _poses([0] * 5, yaws), th.__getitem__, 0.05, 3.0, 0.95)
    assert sel.kept == [0, 2, 4]  # 4 deg from 0, then 5 deg from 4
    # thresholds 0 keep every frame (distinct images)
    sel = select_frames(list(range(8)), _poses([0] * 8), th.__getitem__, 0.0, 0.0, 0.95)
    assert sel.kept == list(range(8))


def test_similarity_thinning_drops_repeated_images():
    th = _random_thumbs(6)
    th[1] = th[0].copy()
    th[2] = th[0] + 0.001  # the same view, a tiny brightness change
    th[4] = th[3].copy()
    calls = []

    def thumb_of(f):
        calls.append(f)
        return th[f]

    sel = select_frames([0, 1, 2, 3, 4, 5], _poses(np.arange(6) * 0.1), thumb_of, 0.05, 3.0, 0.95)
    assert sel.kept == [0, 3, 5] and sel.dropped_similar == [1, 2, 4]
    np.testing.assert_array_equal(sel.thumbs[1], th[3])
    # the pose test runs first: frames of a still camera are not even read
    calls.clear()
    sel = select_frames([0, 1, 2], _poses([0, 0, 0]), thumb_of, 0.05, 3.0, 0.95)
    assert sel.kept == [0] and calls == [0]


@pytest.mark.skipif(not (SHARED / "7scenes-redkitchen").is_dir(), reason="../shared/data/7scenes-redkitchen absent")
def test_pose_thinning_on_real_7scenes_poses():
    """Real hand-held camera poses: the kept frames are those a plain greedy pass over the pose files keeps."""
    folder = SHARED / "7scenes-redkitchen"
    files = sorted(folder.glob("frame-*.pose.txt"))
    poses = np.stack([np.loadtxt(f) for f in files])
    th = _random_thumbs(len(files))
    sel = select_frames(list(range(len(files))), poses, th.__getitem__, 0.05, 3.0, 1.0)
    kept, last = [0], poses[0]
    for i in range(1, len(poses)):
        d = np.linalg.norm(poses[i][:3, 3] - last[:3, 3])
        cos = (np.trace(last[:3, :3].T @ poses[i][:3, :3]) - 1) / 2
        if d >= 0.05 or np.degrees(np.arccos(np.clip(cos, -1, 1))) >= 3.0:
            kept.append(i)
            last = poses[i]
    assert sel.kept == kept
    assert 1 < len(kept) < len(files)  # 30 Hz hand-held: thinned, not emptied
    # consecutive real frames are near-duplicates by the image test too
    from ctem.io.labels import read_rgb

    a = thumbnail(read_rgb(folder / "frame-000150.color.png"))
    b = thumbnail(read_rgb(folder / "frame-000151.color.png"))
    c = thumbnail(read_rgb(folder / "frame-000179.color.png"))
    assert similarity(a, b) > similarity(a, c)


def _units(sizes, seed=0, k=4):
    rng = np.random.default_rng(seed)
    return [Unit(f"t{i}", int(n), rng.integers(0, 1000, k) * int(n)) for i, n in enumerate(sizes)]


def _brute(units, ratios, slack):
    """Pure-python brute force of the documented objective: min D among assignments with E <= min E + slack."""
    q = sum(u.class_pixels for u in units).astype(float)
    q /= q.sum()
    rows = []
    for code in itertools.product(range(3), repeat=len(units)):
        n = [sum(u.images for u, c in zip(units, code, strict=True) if c == s) for s in range(3)]
        if min(n) == 0:
            continue
        e = sum(abs(n[s] / sum(n) - ratios[s]) for s in range(3))
        d = 0.0
        for s in range(3):
            cs = sum((u.class_pixels for u, c in zip(units, code, strict=True) if c == s), np.zeros(len(q)))
            d += 0.5 * np.abs(cs / cs.sum() - q).sum()
        rows.append((e, d, code))
    e_min = min(r[0] for r in rows)
    return e_min, min(r[1] for r in rows if r[0] <= e_min + slack + 1e-12)


def test_exhaustive_assignment_is_the_brute_force_optimum():
    ratios = (0.7, 0.13, 0.17)
    for seed in range(3):
        units = _units(np.random.default_rng(seed).integers(3, 30, 7), seed)
        a = assign_trials(units, ratios, seed=0, slack=0.01)
        e_min, d_min = _brute(units, ratios, 0.01)
        assert a.method == "exhaustive"
        assert a.best_ratio_error == pytest.approx(e_min)
        assert a.ratio_error <= e_min + 0.01 + 1e-12
        assert a.class_distance == pytest.approx(d_min)
        counts = {s: sum(u.images for u in units if a.splits[u.id] == s) for s in SPLITS}
        total = sum(counts.values())
        assert a.achieved == pytest.approx({s: counts[s] / total for s in SPLITS})


def test_local_search_close_to_exhaustive():
    ratios = (0.7, 0.13, 0.17)
    for seed in range(4):
        units = _units(np.random.default_rng(10 + seed).integers(3, 40, 10), seed)
        ex = assign_trials(units, ratios, seed=0)
        ls = assign_trials(units, ratios, seed=0, exhaustive_max=0)
        assert ls.method == "local search"
        assert ls.ratio_error <= ex.best_ratio_error + 0.01 + 1e-12
        assert ls.class_distance <= ex.class_distance + 0.05
        assert set(ls.splits.values()) == set(SPLITS)


def test_fixed_trials_stay_in_train_and_too_few_trials_fail():
    units = _units([10, 10, 10, 10, 40])
    units[4] = Unit("t4", 40, units[4].class_pixels, fixed="train")
    a = assign_trials(units, (0.7, 0.13, 0.17))
    assert a.splits["t4"] == "train"
    assert {a.splits[u] for u in ("t0", "t1", "t2", "t3")} >= {"val", "test"}
    with pytest.raises(CtemError, match="every split needs at least one whole trial"):
        assign_trials(_units([5, 5]), (0.7, 0.13, 0.17))
    with pytest.raises(CtemError, match="every split needs"):
        assign_trials([Unit("p", 5, np.ones(4, int), "train"), *_units([5])], (0.7, 0.13, 0.17))


def test_large_collection_uses_local_search_and_matches_ratios():
    units = _units(np.random.default_rng(3).integers(20, 120, 40), 3)
    a = assign_trials(units, (0.7, 0.13, 0.17), seed=1)
    assert a.method == "local search"
    for s, r in zip(SPLITS, (0.7, 0.13, 0.17), strict=True):
        assert abs(a.achieved[s] - r) < 0.01
