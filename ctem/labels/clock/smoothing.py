"""Smoothing the mocap before the offset search: cubic smoothing splines on overlapping chunks, each with its
penalty chosen by generalised cross-validation, so that sample noise goes and sharp motion stays."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solveh_banded

from ctem.geometry.rotation import continuous


def spline_fit(t: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    """Cubic smoothing spline through (t (n,), Y (n, c)) at its knots: argmin sum (y - g)^2 + lam int g''^2.

    Reinsch's form: (R + lam Q^T Q) gamma = Q^T y, g = y - lam Q gamma, a banded solve (the same values as
    ``scipy.interpolate.make_smoothing_spline`` with that ``lam``).
    """
    t = np.asarray(t, np.float64)
    Y = np.asarray(Y, np.float64)
    h = np.diff(t)
    a, c = 1.0 / h[:-1], 1.0 / h[1:]
    b = -a - c
    ab = np.zeros((3, len(t) - 2))  # upper banded storage of the symmetric pentadiagonal matrix
    ab[2] = (h[:-1] + h[1:]) / 3.0 + lam * (a * a + b * b + c * c)
    ab[1, 1:] = h[1:-1] / 6.0 + lam * (b[:-1] * a[1:] + c[:-1] * b[1:])
    ab[0, 2:] = lam * c[:-2] * a[2:]
    gamma = solveh_banded(ab, a[:, None] * Y[:-2] + b[:, None] * Y[1:-1] + c[:, None] * Y[2:])
    QG = np.zeros_like(Y)
    QG[:-2] += a[:, None] * gamma
    QG[1:-1] += b[:, None] * gamma
    QG[2:] += c[:, None] * gamma
    return Y - lam * QG


LOG_LAMS = np.arange(-16.0, 4.01, 0.25)


def gcv_smooth(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Smoothing splines of every column of Y (n, c) with the penalty chosen per column by generalised
    cross-validation, GCV = mean squared residual / (1 - tr(H) / n)^2, over ``LOG_LAMS`` (quarter decades);
    tr(H) / n is estimated from the fit's response to unit impulses at three interior samples."""
    n, k = Y.shape
    if n < 8:
        return Y.copy()
    probes = np.linspace(n // 4, 3 * n // 4, 3).astype(int)
    E = np.zeros((n, 3))
    E[probes, np.arange(3)] = 1.0
    rhs = np.concatenate([Y, E], 1)
    best = np.full(k, np.inf)
    out = Y.copy()
    for ll in LOG_LAMS:
        F = spline_fit(t, rhs, 10.0**ll)
        h = float(np.mean(F[probes, k + np.arange(3)]))
        if h >= 1.0:
            continue
        score = np.mean((Y - F[:, :k]) ** 2, axis=0) / (1.0 - h) ** 2
        better = score < best
        best[better] = score[better]
        out[:, better] = F[:, :k][:, better]
    return out


def smooth_mocap(stamps: np.ndarray, poses: np.ndarray, max_gap: float = 0.1, chunk: float = 1.6,
                 step: float = 0.4, needed: list[tuple[float, float]] | None = None) -> np.ndarray:
    """(M,) stamps, (M, 7) poses -> (M, 7) poses with the sample noise smoothed away, sharp motion kept.

    Each channel (tx ty tz qx qy qz qw, quaternions sign-continuous) is fitted by cubic smoothing splines
    (:func:`gcv_smooth`) on overlapping chunks of ``chunk`` seconds every ``step`` seconds, blended with
    weights peaking at the chunk centres: the penalty follows the local motion, so a wheel rolling over a
    stone is not smeared (one penalty for a whole trial would, and bias the offset there) while calm
    stretches lose their noise. Segments between gaps longer than ``max_gap`` are fitted separately.
    ``needed``: smooth only around these time intervals (others keep their samples). Quaternions are
    renormalised.
    """
    stamps = np.asarray(stamps, np.float64)
    raw = np.asarray(poses, np.float64).copy()
    raw[:, 3:7] = continuous(raw[:, 3:7])
    acc = np.zeros_like(raw)
    wsum = np.zeros(len(stamps))
    breaks = np.flatnonzero(np.diff(stamps) > max_gap) + 1
    for seg in np.split(np.arange(len(stamps)), breaks):
        t = stamps[seg]
        if len(seg) < 8:
            continue
        centres = t[0] + np.arange(int(np.ceil((t[-1] - t[0]) / step)) + 1) * step
        for cc in centres:
            if needed is not None and not any(a - chunk <= cc <= b + chunk for a, b in needed):
                continue
            sel = np.flatnonzero((t >= cc - chunk / 2) & (t <= cc + chunk / 2))
            if len(sel) < 8:
                continue
            fit = gcv_smooth(t[sel], raw[seg[sel]])
            w = 1e-3 + np.cos(np.pi * (t[sel] - cc) / chunk) ** 2
            acc[seg[sel]] += w[:, None] * fit
            wsum[seg[sel]] += w
    out = raw.copy()
    done = wsum > 0
    out[done] = acc[done] / wsum[done, None]
    out[:, 3:7] /= np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
    return out


__all__ = ["LOG_LAMS", "gcv_smooth", "smooth_mocap", "spline_fit"]
