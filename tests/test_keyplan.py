"""The exact key plan (ctem.labels.keyplan.plan_pairs) against a search of every set of keys."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ctem.labels.keyframes import VisibilityModel, best_plan, greedy_plan
from ctem.labels.keyplan import plan_pairs


def random_model(n: int, window: int, seed: int, samples: int = 40) -> VisibilityModel:
    """Frames that see each other's samples less the farther apart they are (a band of the sample row shifts
    with the distance, so two keys on either side of a frame see different parts of it)."""
    rng = np.random.default_rng(seed)
    valid = np.full(n, samples)
    bits = {}
    for t in range(n):
        for k in range(max(0, t - window), min(n, t + window + 1)):
            if k != t:
                d = k - t
                seen = np.zeros(samples, bool)
                lo, hi = min(samples, 4 * max(d, 0)), max(0, samples + 4 * min(d, 0))
                seen[lo:hi] = rng.random(hi - lo) < rng.uniform(0.8, 1.0)
                bits[(t, k)] = np.packbits(seen)
    return VisibilityModel(n, window, 2, valid, bits)


def fewest(model: VisibilityModel, goal: float) -> tuple[int, float]:
    """(fewest keys, their best least coverage), by trying every set of keys."""
    n = model.num_frames
    for size in range(1, n + 1):
        least = [model.coverages(list(ks)).min() for ks in itertools.combinations(range(n), size)]
        if max(least) >= goal:
            return size, max(least)
    raise AssertionError("every frame as a key always reaches the goal")


@pytest.mark.parametrize("seed", range(6))
def test_plan_pairs_is_the_fewest_keys_when_every_key_is_in_the_window(seed):
    model = random_model(10, 10, seed)
    goal = 0.9
    keys = plan_pairs(model, goal)
    cov = model.coverages(keys)
    size, least = fewest(model, goal)
    assert cov.min() >= goal
    assert len(keys) == size
    assert cov.min() == pytest.approx(least)  # ties go to the highest least coverage


@pytest.mark.parametrize("seed", range(6))
def test_plan_pairs_reaches_the_goal_with_a_short_window(seed):
    model = random_model(12, 3, seed)
    goal = 0.85
    keys = plan_pairs(model, goal)
    assert model.coverages(keys).min() >= goal
    assert len(keys) >= fewest(model, goal)[0]
    assert len(keys) <= len(greedy_plan(model, goal))
    assert len(best_plan(model, goal)) <= len(keys)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_plan_is_the_exact_one_where_greedy_needs_more(seed):
    model = random_model(16, 4, seed)
    goal = 0.9
    exact, greedy = plan_pairs(model, goal), greedy_plan(model, goal)
    assert len(exact) < len(greedy)  # greedy set cover takes the biggest gain first, and pays for it later
    plan = best_plan(model, goal)
    assert len(plan) == len(exact) and model.coverages(plan).min() >= goal
