"""The dominant-parameter estimator (paper eq. 6, with the corrected f2), SI units.

From a wheel's normal force F_N [N], resistive torque M_R [N m], slip s and sinkage z [m], with the wheel
geometry and the non-dominant soil parameters fixed (Table III), eq. 6 gives the sinkage exponent N and
the internal friction angle phi:

* f1 = F_N theta1^2 r_s + 4 M_R sin theta1 - 8 M_R sin(theta1/2)
* N = (ln f1 - ln[4 r theta1 r_s (k_c + k_phi b) cos(theta1/2)(1 - cos(theta1/2))])
  / ln[r (cos(theta1/2) - cos theta1)]
* f2 = exp[r_s (s sin theta1' + sin(theta1/2) + theta1') / K]
  - exp[r_s (2 s sin(theta1/2) + 2 sin theta1' + theta1) / (2K)]
  (the paper prints "s sin theta1'" in the second exponent: a typo, NOTES section 3; "theta'" in the
  first exponent is theta1')
* phi = arctan{-2 r sin(theta1/2) sin theta1 [b c r_s^2 theta1 f2 - 2 M_R e1] / [r_s f1 f2 (cos(theta1/2) + 1)]},
  e1 = exp[r_s (s sin theta1' + sin(theta1/2) + theta1') / K]

Both exponentials of f2 share the factor e1 (f2 = e1 (1 - exp(-j_m / K))), so they are divided out before
evaluating: the same formula without overflow and with ``expm1`` precision for small shear displacements.
"""

from __future__ import annotations

import numpy as np

from ctem.errors import CtemError
from ctem.terramech.model import _first_bad
from ctem.terramech.wheel import SoilParams, WheelParams

INVALID_REASONS = (
    "non-finite input",
    "sinkage outside (min_sinkage, r]",
    "slip outside [0, 1]",
    "no bearing stress left (f1 <= 0)",
    "no shear displacement (j_m <= 0)",
)


def _arrays(force_normal, torque, slip, sinkage):
    return np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (force_normal, torque, slip, sinkage)))


def _terms(F, M, s, z, w: WheelParams):
    """theta1, theta1', f1, j_m for valid-range z (caller guarantees 0 < z <= r)."""
    theta1 = np.arccos(1.0 - z / w.radius)
    theta1p = np.arccos((w.radius - z) / w.shear_radius)
    half = theta1 / 2.0
    f1 = F * theta1**2 * w.shear_radius + 4.0 * M * np.sin(theta1) - 8.0 * M * np.sin(half)
    j_m = w.shear_radius * ((theta1p - half) - (1.0 - s) * (np.sin(theta1p) - np.sin(half)))
    return theta1, theta1p, f1, j_m


def dominant_invalid(
    force_normal, torque, slip, sinkage, wheel: WheelParams | None = None, min_sinkage: float = 0.0
) -> dict[str, np.ndarray]:
    """Why each sample cannot be estimated: reason -> bool mask (True = cannot), broadcast shape.

    Reasons are those of :data:`INVALID_REASONS`, checked in that order; a sample is counted under its
    first reason only, so the masks are disjoint and their sum is the number of samples to skip.
    ``min_sinkage`` [m] lets a caller skip sinkages too small to be observed (N is unobservable there).
    """
    w = wheel or WheelParams()
    F, M, s, z = _arrays(force_normal, torque, slip, sinkage)
    out: dict[str, np.ndarray] = {}
    taken = np.zeros(F.shape, bool)

    def add(reason: str, mask: np.ndarray) -> None:
        nonlocal taken
        mask = mask & ~taken
        out[reason] = mask
        taken = taken | mask

    add(INVALID_REASONS[0], ~(np.isfinite(F) & np.isfinite(M) & np.isfinite(s) & np.isfinite(z)))
    with np.errstate(invalid="ignore"):
        add(INVALID_REASONS[1], ~((z > max(min_sinkage, 0.0)) & (z <= w.radius)))
        add(INVALID_REASONS[2], ~((s >= 0.0) & (s <= 1.0)))
    zz = np.where(taken, 0.5 * w.radius, z)
    ss = np.where(taken, 0.5, s)
    FF = np.where(taken, 1.0, F)
    MM = np.where(taken, 0.0, M)
    _, _, f1, j_m = _terms(FF, MM, ss, zz, w)
    add(INVALID_REASONS[3], ~(f1 > 0.0))
    add(INVALID_REASONS[4], ~(j_m > 0.0))
    return out


def estimate_dominant(
    force_normal, torque, slip, sinkage, wheel: WheelParams | None = None, soil: SoilParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sinkage exponent N and internal friction angle phi [deg] from wheel measurements (eq. 6, corrected f2).

    force_normal F_N [N], torque M_R [N m], slip s in [0, 1], sinkage z [m]: arrays that broadcast to one
    shape (...); returns (N, phi_degrees), both of that shape. Defaults: the wheel and non-dominant soil
    values of Table III. A sample the model cannot explain (see :func:`dominant_invalid`) is a CtemError
    naming the first one; filter with :func:`dominant_invalid` first to skip them with a count.
    """
    w = wheel or WheelParams()
    p = soil or SoilParams()
    F, M, s, z = _arrays(force_normal, torque, slip, sinkage)
    for reason, mask in dominant_invalid(F, M, s, z, w).items():
        if mask.any():
            raise CtemError(
                f"estimate_dominant: {int(mask.sum())} sample(s) with {reason}, first at {_first_bad(mask)} "
                f"(F_N={F[mask].ravel()[0]!r} N, M_R={M[mask].ravel()[0]!r} N m, s={s[mask].ravel()[0]!r}, "
                f"z={z[mask].ravel()[0]!r} m)"
            )
    r, b, rs, K, c = w.radius, w.width, w.shear_radius, p.shear_modulus, p.cohesion
    theta1, theta1p, f1, j_m = _terms(F, M, s, z, w)
    half = theta1 / 2.0
    cos_h = np.cos(half)
    N = (np.log(f1) - np.log(4.0 * r * theta1 * rs * (p.k_c + p.k_phi * b) * cos_h * (1.0 - cos_h))) / np.log(
        r * (cos_h - np.cos(theta1))
    )
    # f2 / e1 and (2 M_R e1) / e1 with e1 = exp[r_s (s sin theta1' + sin(theta1/2) + theta1') / K]
    f2_scaled = -np.expm1(-j_m / K)
    tan_phi = (
        -2.0 * r * np.sin(half) * np.sin(theta1) * (b * c * rs**2 * theta1 * f2_scaled - 2.0 * M)
        / (rs * f1 * f2_scaled * (cos_h + 1.0))
    )
    return N, np.degrees(np.arctan(tan_phi))
