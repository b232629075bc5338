"""Route metrics (paper section V.C; the definitions are ours and are written into every output).

A route sample pairs what the network predicted for a wheel contact point seen ahead (mixture mean mu and
std sigma) with the in-situ estimate (eq. 6) when the wheel gets there.

* Full-scale error: mean over samples of |mu - in-situ| / (S_max - S_min), with a fixed scale per property
  (N in [0, 2], phi in [0, 90] deg).
* Interval coverage: fraction of samples with |in-situ - mu| <= sigma (a Gaussian's nominal is 0.683);
  beside it the coverage that the predicted mixture itself implies (mean over samples of the mixture's
  probability mass within mu +- sigma).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctem.errors import CtemError

PROPERTIES = ("N", "phi")
FULL_SCALE: dict[str, tuple[float, float]] = {"N": (0.0, 2.0), "phi": (0.0, 90.0)}
PAPER = {"full_scale_error": {"N": 0.125, "phi": 0.108}, "coverage": {"N": 0.585, "phi": 0.623}}
GAUSSIAN_NOMINAL_COVERAGE = 0.6826894921370859
DEFINITIONS = {
    "full_scale_error": "mean over route samples of |predicted mean - in-situ estimate| / (S_max - S_min); "
    "S = [0, 2] for N and [0, 90] deg for phi",
    "coverage": "fraction of route samples with |in-situ estimate - predicted mean| <= predicted std",
    "implied_coverage": "mean over route samples of the predicted mixture's probability within mean +- std "
    "(a single Gaussian: 0.683)",
}


def _vectors(*arrays, names):
    out = [np.asarray(a, np.float64).ravel() for a in arrays]
    n = out[0].size
    for name, a in zip(names, out, strict=True):
        if a.size != n:
            raise CtemError(f"route metrics: {name} has {a.size} samples, expected {n}")
        if not np.isfinite(a).all():
            first = int(np.argmin(np.isfinite(a)))
            raise CtemError(f"route metrics: {name} has non-finite values, first at sample {first}")
    if n == 0:
        raise CtemError("route metrics: no route samples")
    return out


def full_scale_error(predicted_mean, in_situ, scale: tuple[float, float]) -> float:
    """Mean |predicted_mean - in_situ| / (scale[1] - scale[0]) over samples (n,)."""
    mu, x = _vectors(predicted_mean, in_situ, names=("predicted mean", "in-situ estimate"))
    lo, hi = scale
    if not hi > lo:
        raise CtemError(f"route metrics: full scale must have S_max > S_min, got {scale}")
    return float(np.mean(np.abs(mu - x)) / (hi - lo))


def interval_coverage(predicted_mean, predicted_std, in_situ) -> float:
    """Fraction of samples (n,) with |in_situ - predicted_mean| <= predicted_std."""
    mu, sd, x = _vectors(predicted_mean, predicted_std, in_situ, names=("predicted mean", "predicted std", "in-situ"))
    if (sd < 0).any():
        raise CtemError("route metrics: negative predicted std")
    return float(np.mean(np.abs(x - mu) <= sd))


@dataclass(frozen=True)
class RouteScore:
    """Metrics of one property over a set of route samples."""

    n: int
    full_scale_error: float
    coverage: float
    implied_coverage: float | None = None

    def to_dict(self) -> dict:
        out = {"samples": self.n, "full_scale_error": self.full_scale_error, "coverage": self.coverage}
        if self.implied_coverage is not None:
            out["implied_coverage"] = self.implied_coverage
        return out


def score_route(predicted_mean, predicted_std, in_situ, prop: str, implied=None) -> RouteScore:
    """Full-scale error and coverage of property ``prop`` ("N" or "phi") over samples (n,).

    ``implied`` (n,): per-sample mixture coverage (:func:`ctem.properties.mixture.mixture_coverage`), averaged.
    """
    if prop not in FULL_SCALE:
        raise CtemError(f"route metrics: unknown property {prop!r} (one of {', '.join(FULL_SCALE)})")
    mu = np.asarray(predicted_mean, np.float64).ravel()
    imp = None
    if implied is not None:
        (imp_arr,) = _vectors(implied, names=("implied coverage",))
        if imp_arr.size != mu.size:
            raise CtemError(f"route metrics: implied coverage has {imp_arr.size} samples, expected {mu.size}")
        imp = float(imp_arr.mean())
    return RouteScore(
        n=int(mu.size),
        full_scale_error=full_scale_error(predicted_mean, in_situ, FULL_SCALE[prop]),
        coverage=interval_coverage(predicted_mean, predicted_std, in_situ),
        implied_coverage=imp,
    )
