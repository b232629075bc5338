"""Semantic-to-property inference (paper eq. 7-9): per-pixel class probabilities -> mixture mean and std.

mean = sum_i p_i mu_i; variance = sum_i p_i (mu_i^2 + sigma_i^2) - mean^2 (law of total variance; the paper
prints "- mu_i^2", which drops the between-class spread: NOTES section 4). Evaluated as
sum_i p_i ((mu_i - mean)^2 + sigma_i^2), the same quantity without cancellation.
"""

from __future__ import annotations

import numpy as np

from ctem.errors import CtemError

PROBABILITY_TOLERANCE = 1e-3


def mixture(probabilities, mu, sigma) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the mixture of per-class Gaussians weighted by class probabilities.

    probabilities (..., K), each row summing to 1 (within 1e-3) and non-negative; mu (K,), sigma (K,) >= 0.
    Returns (mean, std), float64 arrays of shape (...). Evaluated in float64: a one-hot row returns that
    class's mu and sigma exactly.
    """
    p = np.asarray(probabilities, np.float64)
    mu = np.asarray(mu, np.float64)
    sigma = np.asarray(sigma, np.float64)
    if mu.ndim != 1 or sigma.shape != mu.shape:
        raise CtemError(f"mixture: mu and sigma must be (K,) alike, got {mu.shape} and {sigma.shape}")
    if p.ndim < 1 or p.shape[-1] != mu.size:
        raise CtemError(f"mixture: probabilities must be (..., {mu.size}) for {mu.size} classes, got {p.shape}")
    if not (np.isfinite(mu).all() and np.isfinite(sigma).all()) or (sigma < 0).any():
        raise CtemError(f"mixture: class mu and sigma must be finite and sigma >= 0, got mu={mu}, sigma={sigma}")
    if not np.isfinite(p).all():
        bad = np.argwhere(~np.isfinite(p))[0]
        raise CtemError(f"mixture: probabilities are not finite at {tuple(int(i) for i in bad)}")
    if (p < 0).any():
        bad = np.argwhere(p < 0)[0]
        raise CtemError(f"mixture: negative probability at {tuple(int(i) for i in bad)}")
    total = p.sum(axis=-1)
    off = np.abs(total - 1.0) > PROBABILITY_TOLERANCE
    if off.any():
        bad = np.argwhere(off)[0]
        raise CtemError(
            f"mixture: probabilities at {tuple(int(i) for i in bad)} sum to {total[tuple(bad)]!r}, not 1"
        )
    mean = p @ mu
    var = np.einsum("...k,...k->...", p, (mu - mean[..., None]) ** 2 + sigma**2)
    return mean, np.sqrt(np.maximum(var, 0.0))


def mixture_coverage(probabilities, mu, sigma, mean=None, std=None) -> np.ndarray:
    """Probability (...) that a draw from the mixture lies within one mixture std of the mixture mean.

    The coverage the predictive distribution itself implies (a single Gaussian's is 0.683); a class with
    sigma 0 counts as a point mass. probabilities (..., K), mu and sigma (K,).
    """
    from scipy.special import ndtr

    p = np.asarray(probabilities, np.float64)
    mu = np.asarray(mu, np.float64)
    sigma = np.asarray(sigma, np.float64)
    if mean is None or std is None:
        mean, std = mixture(p, mu, sigma)
    lo = (mean - std)[..., None]
    hi = (mean + std)[..., None]
    point = sigma == 0.0
    safe = np.where(point, 1.0, sigma)
    mass = ndtr((hi - mu) / safe) - ndtr((lo - mu) / safe)
    inside = np.where(point, ((mu >= lo) & (mu <= hi)).astype(np.float64), mass)
    return np.einsum("...k,...k->...", p, inside)
