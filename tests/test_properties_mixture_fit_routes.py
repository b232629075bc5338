"""Class fits (eq. 4-5), the mixture (eq. 7-9, corrected variance) and route metrics."""

from __future__ import annotations

import numpy as np
import pytest

from ctem.errors import CtemError
from ctem.properties import (
    FULL_SCALE,
    fit_classes,
    fit_gaussian,
    full_scale_error,
    interval_coverage,
    mixture,
    mixture_coverage,
    score_route,
)

MU = np.array([1.36, 1.28, 0.92, 0.10, 0.10, 0.0])
SIGMA = np.array([0.25, 0.32, 0.27, 0.01, 0.01, 0.0])


def test_mle_is_numpy_mean_and_population_variance():
    x = np.random.default_rng(0).normal(0.9, 0.3, 57)
    mu, sigma = fit_gaussian(x)
    assert mu == pytest.approx(np.mean(x), rel=1e-14)
    assert sigma**2 == pytest.approx(np.var(x, ddof=0), rel=1e-12)
    assert sigma != pytest.approx(np.std(x, ddof=1), rel=1e-6)


def test_fit_classes_groups_by_class():
    rng = np.random.default_rng(1)
    c = rng.integers(0, 3, 300)
    N = rng.normal(1.0, 0.2, 300)
    phi = rng.normal(30, 5, 300)
    fits = fit_classes(N, phi, c, [0, 1, 2, 4])
    assert fits[4] is None
    for k in (0, 1, 2):
        sel = c == k
        assert fits[k].n == sel.sum()
        assert fits[k].N_mu == pytest.approx(N[sel].mean())
        assert fits[k].phi_sigma == pytest.approx(phi[sel].std())


def test_mixture_matches_monte_carlo():
    rng = np.random.default_rng(2)
    p = np.array([0.5, 0.2, 0.1, 0.15, 0.0, 0.05])
    mean, std = mixture(p, MU, SIGMA)
    n = 400_000
    k = rng.choice(6, size=n, p=p)
    x = rng.normal(MU[k], SIGMA[k])
    assert mean == pytest.approx(x.mean(), abs=4 * x.std() / np.sqrt(n))
    assert std == pytest.approx(x.std(), rel=0.01)
    # the printed variance without the between-class spread would be far smaller
    assert np.sqrt(np.sum(p * SIGMA**2)) < 0.7 * std


def test_one_class_map_returns_that_class_exactly():
    probs = np.zeros((4, 5, 6))
    cls = np.array([[0, 1, 2, 3, 5]] * 4)
    np.put_along_axis(probs, cls[..., None], 1.0, axis=-1)
    mean, std = mixture(probs, MU, SIGMA)
    assert np.array_equal(mean, MU[cls])
    assert np.array_equal(std, SIGMA[cls])


def test_mixture_rejects_bad_probabilities():
    with pytest.raises(CtemError, match="sum to"):
        mixture(np.array([0.5, 0.2, 0, 0, 0, 0]), MU, SIGMA)
    with pytest.raises(CtemError, match="not finite"):
        mixture(np.array([np.nan, 1, 0, 0, 0, 0]), MU, SIGMA)
    with pytest.raises(CtemError, match=r"\(\.\.\., 6\)"):
        mixture(np.ones((2, 5)) / 5, MU, SIGMA)


def test_mixture_coverage_single_gaussian_and_point_mass():
    probs = np.eye(6)[[0, 5]]
    cov = mixture_coverage(probs, MU, SIGMA)
    assert cov[0] == pytest.approx(0.682689492, abs=1e-8)
    assert cov[1] == 1.0


def test_route_metrics_on_a_hand_made_case():
    mu = np.array([1.0, 1.25, 0.75, 1.5])
    sd = np.array([0.125, 0.125, 0.25, 0.25])
    truth = np.array([1.0625, 1.5, 0.5, 1.5])
    # |errors| = 0.0625, 0.25, 0.25, 0 -> mean 0.140625 over a full scale of 2
    assert full_scale_error(mu, truth, FULL_SCALE["N"]) == 0.0703125
    # inside: yes, no, yes (on the boundary counts), yes
    assert interval_coverage(mu, sd, truth) == 0.75
    score = score_route(mu * 36, sd * 36, truth * 36, "phi", implied=[0.5, 0.6, 0.7, 0.8])
    assert score.full_scale_error == pytest.approx(0.140625 * 36 / 90)
    assert score.coverage == 0.75
    assert score.implied_coverage == pytest.approx(0.65)
    assert score.to_dict()["samples"] == 4


def test_route_metrics_refuse_empty_or_nan():
    with pytest.raises(CtemError, match="no route samples"):
        full_scale_error([], [], (0, 2))
    with pytest.raises(CtemError, match="non-finite"):
        interval_coverage([1.0], [np.nan], [1.0])
