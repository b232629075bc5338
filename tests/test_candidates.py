"""ctem.splits.candidates: the candidate search finds (>= 0.99 of) the cross-trial pairs that the exact block SSIM
of all pairs finds above the threshold, on synthetic thumbnails with planted near-duplicates (repeated, with
noise, brightness changes and small shifts), and its candidates grow linearly with the thumbnails."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ctem.splits.candidates import MARGIN, candidate_pairs, descriptors, near_duplicate_pairs
from ctem.splits.similarity import similarity_matrix, thumbnail

THRESHOLD = 0.95  # build-splits' default max_similarity


def _texture(rng: np.random.Generator) -> np.ndarray:
    """(96, 128) float32 in [0, 1]: smooth random terrain-like texture at three scales, random contrast."""
    img = np.zeros((96, 128), np.float32)
    for sigma, amp in ((1.0, rng.uniform(0.02, 0.1)), (4.0, rng.uniform(0.05, 0.2)), (12.0, rng.uniform(0.1, 0.3))):
        n = cv2.GaussianBlur(rng.normal(size=(96, 128)).astype(np.float32), (0, 0), sigma)
        img += amp * n / (n.std() + 1e-6)
    return img + rng.uniform(0.3, 0.7)


def _perturb(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    kind = rng.integers(4)
    if kind in (0, 3):  # a shift of up to one pixel (half a thumbnail pixel)
        dx, dy = rng.integers(-1, 2, 2)
        img = cv2.warpAffine(img, np.float32([[1, 0, dx], [0, 1, dy]]), (128, 96), borderMode=cv2.BORDER_REFLECT)
    if kind in (1, 3):  # brightness
        img = img * rng.uniform(0.95, 1.05) + rng.uniform(-0.03, 0.03)
    if kind in (2, 3):  # noise
        img = img + rng.normal(0, rng.uniform(0.005, 0.02), img.shape).astype(np.float32)
    return img


def make_set(n: int, groups: int, seed: int, planted: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """n thumbnails in ``groups`` trials (contiguous blocks); a fraction ``planted`` of them perturbed copies of
    an image of an earlier trial (some copied more than once)."""
    rng = np.random.default_rng(seed)
    group = np.arange(n) * groups // n
    images: list[np.ndarray] = []
    for i in range(n):
        earlier = int(np.searchsorted(group, group[i]))  # images of earlier trials: [0, earlier)
        if earlier and rng.random() < planted:
            images.append(_perturb(images[int(rng.integers(earlier))], rng))
        else:
            images.append(_texture(rng))
    rgb = [np.repeat((np.clip(im, 0, 1) * 255).round().astype(np.uint8)[..., None], 3, axis=2) for im in images]
    return np.stack([thumbnail(x) for x in rgb]), group


def all_pairs(s: np.ndarray, group: np.ndarray, threshold: float) -> set[tuple[int, int]]:
    """The truth from the all-pairs similarity matrix ``s``."""
    i, j = np.nonzero(np.triu(s > threshold, 1))
    keep = group[i] != group[j]
    return set(zip(i[keep].tolist(), j[keep].tolist(), strict=True))


@pytest.fixture(scope="module")
def planted():
    thumbs, group = make_set(700, 10, seed=1)
    sim = similarity_matrix(thumbs, thumbs)
    return thumbs, group, all_pairs(sim, group, THRESHOLD), sim


def test_recall_against_all_pairs(planted):
    thumbs, group, truth, _ = planted
    assert len(truth) >= 80  # the planted copies are mostly above the threshold
    pairs, sim = near_duplicate_pairs(thumbs, group, threshold=THRESHOLD)
    found = set(map(tuple, pairs.tolist()))
    assert len(found & truth) >= 0.99 * len(truth), (len(found & truth), len(truth))
    assert found <= truth  # the exact test decides
    # the similarities are the exact test's
    assert np.allclose(sim, [similarity_matrix(thumbs[i][None], thumbs[j][None])[0, 0] for i, j in pairs], atol=1e-12)


def test_pairs_are_across_trials_sorted_and_few(planted):
    thumbs, group, truth, _ = planted
    cand = candidate_pairs(thumbs, group, threshold=THRESHOLD)
    assert cand.dtype == np.int64 and cand.shape[1] == 2
    assert np.all(cand[:, 0] < cand[:, 1]) and np.all(group[cand[:, 0]] != group[cand[:, 1]])
    assert np.array_equal(cand, np.unique(cand, axis=0))
    assert len(cand) <= 3 * len(truth) + 10  # the index proposes little beyond the true pairs
    assert np.array_equal(cand, candidate_pairs(thumbs, group, threshold=THRESHOLD))  # same input, same output


def test_descriptor_distance_follows_ssim(planted):
    """The radius argument: a pair near or above the threshold has squared descriptor distance <= MARGIN (1 -
    SSIM) (far pairs may be anywhere beyond)."""
    thumbs, group, truth, s = planted
    d = descriptors(thumbs)
    i, j = np.nonzero(np.triu(s > 0.9, 1))
    assert len(i) >= len(truth)
    d2 = ((d[i] - d[j]) ** 2).sum(axis=1)
    assert np.all(d2 <= MARGIN * (1 - s[i, j]) + 1e-6), float((d2 / (1 - s[i, j])).max())


def test_candidates_grow_linearly():
    counts = []
    for n in (400, 800, 1600):
        thumbs, group = make_set(n, n // 80, seed=n)
        counts.append(len(candidate_pairs(thumbs, group, threshold=THRESHOLD)))
    ratios = [c / n for c, n in zip(counts, (400, 800, 1600), strict=True)]
    assert max(ratios) <= 1.6 * min(ratios), counts
    slope = np.polyfit(np.log([400, 800, 1600]), np.log(counts), 1)[0]
    assert 0.7 < slope < 1.3, (slope, counts)


def test_edge_cases():
    thumbs, group = make_set(20, 2, seed=3)
    assert candidate_pairs(thumbs, np.zeros(20), threshold=THRESHOLD).shape == (0, 2)  # one trial: no pairs
    assert candidate_pairs(thumbs[:1], group[:1]).shape == (0, 2)
    assert candidate_pairs(thumbs, group, threshold=1.0).shape == (0, 2)  # nothing is above 1
    assert near_duplicate_pairs(list(thumbs), group)[0].shape[1] == 2  # a list of thumbnails works too
    with pytest.raises(ValueError, match="threshold"):
        candidate_pairs(thumbs, group, threshold=0.0)
    with pytest.raises(ValueError, match="groups"):
        candidate_pairs(thumbs, group[:5])


def test_a_crowd_of_near_copies_hides_no_pair():
    """One view in 80 trials (more than NEIGHBOURS near-copies): every one of its 80 * 79 / 2 pairs is found."""
    rng = np.random.default_rng(5)
    base = _texture(rng)
    images = [base * rng.uniform(0.98, 1.02) + rng.normal(0, 0.005, base.shape) for _ in range(80)]
    images += [_texture(rng) for _ in range(200)]
    rgb = [np.repeat((np.clip(im, 0, 1) * 255).round().astype(np.uint8)[..., None], 3, axis=2) for im in images]
    thumbs = np.stack([thumbnail(x) for x in rgb])
    group = np.r_[np.arange(80), np.arange(200) % 80]
    truth = all_pairs(similarity_matrix(thumbs, thumbs), group, THRESHOLD)
    assert len(truth) >= 0.9 * 80 * 79 / 2
    found = set(map(tuple, near_duplicate_pairs(thumbs, group, threshold=THRESHOLD)[0].tolist()))
    assert found == truth


def _drop_all_pairs(plans, threshold):
    """The all-pairs reference of drop_cross_trial (the code it replaced): each trial against every kept frame
    of the earlier ones."""
    dropped, kept = {}, []
    for p in sorted(plans, key=lambda p: (p.kind == "partial", p.trial.id)):
        th = np.stack(p.selection.thumbs)
        drop = set()
        if kept:
            sim = similarity_matrix(th, np.stack(kept))
            drop = {f for f, row in zip(p.selection.kept, sim, strict=True) if np.any(row > threshold)}
        kept += [t for f, t in zip(p.selection.kept, th, strict=True) if f not in drop]
        dropped[p.trial.id] = drop
    return dropped


def test_drop_cross_trial_matches_all_pairs(planted):
    from types import SimpleNamespace

    from ctem.splits.plan import drop_cross_trial

    thumbs, group, truth, _ = planted
    plans = []
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        sel = SimpleNamespace(kept=[int(i) for i in idx], thumbs=list(thumbs[idx].astype(np.float32)))
        kind = "partial" if g in (2, 7) else "full"  # partial trials come last whatever their ids
        plans.append(SimpleNamespace(trial=SimpleNamespace(id=f"t{9 - g}"), kind=kind, selection=sel,
                                     dropped_cross=set()))
    drop_cross_trial(plans, THRESHOLD)
    want = _drop_all_pairs(plans, THRESHOLD)
    assert sum(map(len, want.values())) >= 50
    assert {p.trial.id: p.dropped_cross for p in plans} == want


def test_projection_of_few_or_equal_descriptors():
    from ctem.splits.candidates import project

    thumbs, group = make_set(5, 2, seed=4)
    assert project(descriptors(thumbs)).shape[0] == 5  # 5 rows span at most 4 axes
    same = np.repeat(thumbs[:1], 6, axis=0)
    assert project(descriptors(same)).shape == (6, 1)
    pairs, sim = near_duplicate_pairs(same, np.arange(6) % 3, threshold=THRESHOLD)
    assert len(pairs) == 12 and np.allclose(sim, 1.0)  # 15 pairs, 3 of them within a group
