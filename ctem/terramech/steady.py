"""Steady-state filter: the estimator (eq. 6) assumes a steady wheel, so samples at terrain junctions,
during accelerations and next to gaps in the log are discarded before estimating.

Definitions (all stated in the output of ``ctem fit-properties``):

* acceleration: the slope of a least-squares line through the wheel's ground speed v, and through its rim
  speed r_s omega, over a centred window of ``window`` seconds; a sample is unsteady if either slope
  exceeds ``max_accel`` [m/s^2] in magnitude.
* junction: a change of the terrain class under the wheel between consecutive samples; samples within
  ``junction_margin`` metres of travelled wheel distance of a junction are discarded (the wheel straddles
  both terrains and its sinkage settles over a few centimetres).
* gap: consecutive stamps further apart than ``max_gap`` seconds; samples within half a window of a gap
  are discarded (their speed slope spans the gap).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ctem.errors import CtemError
from ctem.terramech.wheel import WheelParams

STEADY_REASONS = ("gap in the log", "acceleration", "terrain junction")


@dataclass(frozen=True)
class SteadyResult:
    """keep: (M,) bool, True for steady samples; discarded: reason -> count (first reason of each sample);
    masks: reason -> (M,) bool, the samples each test rejects on its own (they may overlap)."""

    keep: np.ndarray
    discarded: dict[str, int]
    masks: dict[str, np.ndarray]


def window_slope(stamp: np.ndarray, values: np.ndarray, window: float) -> np.ndarray:
    """(M,) least-squares slope of ``values`` (M,) against ``stamp`` (M,) [s] over a centred time window.

    Windows are clipped at the ends of the log; a window with fewer than 3 samples (or no spread in
    time) has slope 0 and is reported by :func:`steady_mask` as a gap.
    """
    t = np.asarray(stamp, np.float64)
    y = np.asarray(values, np.float64)
    u = t - t[0]
    lo = np.searchsorted(u, u - window / 2.0, side="left")
    hi = np.searchsorted(u, u + window / 2.0, side="right")

    def csum(a: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(a)])

    c1, cu, cuu, cy, cuy = csum(np.ones_like(u)), csum(u), csum(u * u), csum(y), csum(u * y)
    n = c1[hi] - c1[lo]
    su, suu, sy, suy = cu[hi] - cu[lo], cuu[hi] - cuu[lo], cy[hi] - cy[lo], cuy[hi] - cuy[lo]
    den = n * suu - su * su
    ok = (n >= 3) & (den > 1e-12 * np.maximum(n * suu, 1e-300))
    slope = np.zeros_like(u)
    slope[ok] = (n[ok] * suy[ok] - su[ok] * sy[ok]) / den[ok]
    return slope


def steady_mask(
    stamp,
    speed,
    omega,
    wheel: WheelParams | None = None,
    *,
    classes=None,
    window: float = 0.5,
    max_accel: float = 0.1,
    junction_margin: float = 0.15,
    max_gap: float | None = None,
) -> SteadyResult:
    """Which samples of one wheel are steady enough for the estimator.

    stamp (M,) [s], strictly increasing; speed (M,) wheel ground speed [m/s]; omega (M,) wheel angular speed
    [rad/s]; classes (M,) optional int terrain class under the wheel per sample. ``max_gap`` defaults to
    3x the median sample interval. Returns a :class:`SteadyResult`.
    """
    w = wheel or WheelParams()
    t = np.asarray(stamp, np.float64)
    v = np.asarray(speed, np.float64)
    om = np.asarray(omega, np.float64)
    if t.ndim != 1 or v.shape != t.shape or om.shape != t.shape:
        raise CtemError(f"steady_mask: stamp, speed and omega must be (M,) alike, got {t.shape}, {v.shape}, {om.shape}")
    m = t.size
    if m == 0:
        return SteadyResult(
            np.zeros(0, bool), dict.fromkeys(STEADY_REASONS, 0), {r: np.zeros(0, bool) for r in STEADY_REASONS}
        )
    for name, a in (("stamp", t), ("speed", v), ("omega", om)):
        if not np.isfinite(a).all():
            first = int(np.argmin(np.isfinite(a)))
            raise CtemError(f"steady_mask: {name} has non-finite values, first at index {first}")
    dt = np.diff(t)
    if (dt <= 0).any():
        raise CtemError(f"steady_mask: stamps are not strictly increasing at index {int(np.argmax(dt <= 0)) + 1}")
    if max_gap is None:
        max_gap = 3.0 * float(np.median(dt)) if dt.size else np.inf

    # gaps: samples within half a window of a too-long interval
    gap = np.zeros(m, bool)
    big = np.flatnonzero(dt > max_gap)
    if big.size:
        t_gap_start, t_gap_end = t[big], t[big + 1]
        # distance in time from each sample to the nearest gap interval
        k = np.searchsorted(t_gap_start, t, side="left")
        near = np.zeros(m, bool)
        for kk in (k - 1, k):
            valid = (kk >= 0) & (kk < big.size)
            kc = np.clip(kk, 0, big.size - 1)
            d = np.maximum(np.maximum(t_gap_start[kc] - t, t - t_gap_end[kc]), 0.0)
            near |= valid & (d <= window / 2.0)
        gap = near
    n_in = np.searchsorted(t, t + window / 2.0, side="right") - np.searchsorted(t, t - window / 2.0, side="left")
    gap |= n_in < 3

    accel = (np.abs(window_slope(t, v, window)) > max_accel) | (
        np.abs(window_slope(t, w.shear_radius * om, window)) > max_accel
    )

    junction = np.zeros(m, bool)
    if classes is not None:
        c = np.asarray(classes)
        if c.shape != t.shape:
            raise CtemError(f"steady_mask: classes must be (M,) like stamp, got {c.shape}")
        change = np.flatnonzero(c[1:] != c[:-1])  # junction between sample i and i+1
        if change.size:
            dist = np.concatenate([[0.0], np.cumsum(np.abs(v[1:]) * dt)])
            d_j = 0.5 * (dist[change] + dist[change + 1])
            k = np.searchsorted(d_j, dist)
            for kk in (k - 1, k):
                valid = (kk >= 0) & (kk < d_j.size)
                kc = np.clip(kk, 0, d_j.size - 1)
                junction |= valid & (np.abs(dist - d_j[kc]) <= junction_margin)
            # the samples on either side of a change always straddle it
            junction[change] = True
            junction[change + 1] = True

    discarded = {}
    masks = dict(zip(STEADY_REASONS, (gap, accel, junction), strict=True))
    taken = np.zeros(m, bool)
    for reason, mask in masks.items():
        new = mask & ~taken
        discarded[reason] = int(new.sum())
        taken |= new
    return SteadyResult(~taken, discarded, masks)
