"""Gaussian fits of estimated properties per terrain class by maximum likelihood (paper eq. 4-5).

mu = mean(x); sigma^2 = mean((x - mu)^2), the population variance (the MLE), not the n-1 estimator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctem.errors import CtemError


def fit_gaussian(values) -> tuple[float, float]:
    """Maximum-likelihood (mu, sigma) of 1-D samples (n,), n >= 1, all finite."""
    x = np.asarray(values, np.float64).ravel()
    if x.size == 0:
        raise CtemError("fit_gaussian: no samples")
    if not np.isfinite(x).all():
        raise CtemError(f"fit_gaussian: {int((~np.isfinite(x)).sum())} non-finite sample(s)")
    mu = float(x.mean())
    return mu, float(np.sqrt(np.mean((x - mu) ** 2)))


@dataclass(frozen=True)
class ClassFit:
    """One class's fitted distribution: N and phi (degrees) Gaussians and the sample count behind them."""

    n: int
    N_mu: float
    N_sigma: float
    phi_mu: float
    phi_sigma: float


def fit_classes(N, phi, class_ids, ids: list[int]) -> dict[int, ClassFit | None]:
    """Fit N and phi per class: N, phi, class_ids are (n,) alike; ``ids`` lists the classes to fit.

    Returns class id -> :class:`ClassFit`, or None for a class without samples.
    """
    N = np.asarray(N, np.float64).ravel()
    phi = np.asarray(phi, np.float64).ravel()
    c = np.asarray(class_ids).ravel()
    if not (N.shape == phi.shape == c.shape):
        raise CtemError(
            f"fit_classes: N, phi and class_ids must have the same length, got {N.size}, {phi.size}, {c.size}"
        )
    out: dict[int, ClassFit | None] = {}
    for k in ids:
        sel = c == k
        if not sel.any():
            out[k] = None
            continue
        n_mu, n_sigma = fit_gaussian(N[sel])
        p_mu, p_sigma = fit_gaussian(phi[sel])
        out[k] = ClassFit(int(sel.sum()), n_mu, n_sigma, p_mu, p_sigma)
    return out
