"""The forward wheel-terrain model that the dominant-parameter estimator (eq. 6) inverts exactly.

Linearised stress distribution with its peak at theta_m = theta1 / 2 (NOTES section 3), SI units:

* theta1 = arccos(1 - z / r) (entry angle from sinkage z); theta1' = arccos((r - z) / r_s) (lug-tip entry
  angle; our reading of the paper's lug-equivalent angle)
* z_m = r (cos(theta1/2) - cos theta1); sigma_m = (k_c / b + k_phi) z_m^N
* j_m = r_s [(theta1' - theta1/2) - (1 - s)(sin theta1' - sin(theta1/2))]
* tau_m = (c + sigma_m tan phi)(1 - exp(-j_m / K))
* F_N = r b sigma_m Ic + r_s b tau_m Is, Ic = (4/theta1) cos(theta1/2)(1 - cos(theta1/2)),
  Is = (2/theta1)(2 sin(theta1/2) - sin theta1)
* M_R = r_s^2 b tau_m theta1 / 2
"""

from __future__ import annotations

import numpy as np

from ctem.errors import CtemError
from ctem.terramech.wheel import SoilParams, WheelParams


def _first_bad(mask: np.ndarray) -> str:
    idx = np.argwhere(mask)[0]
    return f"index {tuple(int(i) for i in idx) if idx.size > 1 else int(idx[0])}"


def _check_finite(name: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        raise CtemError(f"{name}: {int(bad.sum())} non-finite value(s), first at {_first_bad(bad)}")


def entry_angles(sinkage, wheel: WheelParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Entry angle theta1 and lug-tip entry angle theta1' [rad] of sinkage (...) [m] -> two (...) arrays.

    Sinkage must lie in (0, r]: beyond the rim radius the model has no meaning.
    """
    w = wheel or WheelParams()
    z = np.asarray(sinkage, np.float64)
    _check_finite("sinkage", z)
    bad = ~((z > 0.0) & (z <= w.radius))
    if bad.any():
        raise CtemError(
            f"sinkage: {int(bad.sum())} value(s) outside (0, {w.radius}] m (the wheel radius), "
            f"first at {_first_bad(bad)} = {z[bad].ravel()[0]!r}"
        )
    theta1 = np.arccos(1.0 - z / w.radius)
    theta1p = np.arccos((w.radius - z) / w.shear_radius)
    return theta1, theta1p


def normal_stress(N, sinkage, wheel: WheelParams | None = None, soil: SoilParams | None = None) -> np.ndarray:
    """Peak normal stress sigma_m [Pa] for sinkage exponent N (...) and sinkage (...) [m]."""
    w = wheel or WheelParams()
    p = soil or SoilParams()
    theta1, _ = entry_angles(sinkage, w)
    z_m = w.radius * (np.cos(theta1 / 2.0) - np.cos(theta1))
    return (p.k_c / w.width + p.k_phi) * z_m ** np.asarray(N, np.float64)


def shear_displacement(slip, sinkage, wheel: WheelParams | None = None) -> np.ndarray:
    """Shear displacement j_m [m] at the stress peak for slip (...) in [0, 1] and sinkage (...) [m]."""
    w = wheel or WheelParams()
    theta1, theta1p = entry_angles(sinkage, w)
    s = np.asarray(slip, np.float64)
    return w.shear_radius * ((theta1p - theta1 / 2.0) - (1.0 - s) * (np.sin(theta1p) - np.sin(theta1 / 2.0)))


def forward(
    N, phi_degrees, slip, sinkage, wheel: WheelParams | None = None, soil: SoilParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Normal force F_N [N] and resistive torque M_R [N m] of the wheel, vectorised (broadcast) over arrays.

    N: sinkage exponent (...); phi_degrees: internal friction angle (...) [deg]; slip (...) in [0, 1];
    sinkage (...) [m] in (0, r]. Returns two arrays of the broadcast shape.
    """
    w = wheel or WheelParams()
    p = soil or SoilParams()
    N = np.asarray(N, np.float64)
    phi = np.asarray(phi_degrees, np.float64)
    s = np.asarray(slip, np.float64)
    for name, a in (("N", N), ("phi_degrees", phi), ("slip", s)):
        _check_finite(name, a)
    theta1, theta1p = entry_angles(sinkage, w)
    half = theta1 / 2.0
    z_m = w.radius * (np.cos(half) - np.cos(theta1))
    sigma_m = (p.k_c / w.width + p.k_phi) * z_m**N
    j_m = w.shear_radius * ((theta1p - half) - (1.0 - s) * (np.sin(theta1p) - np.sin(half)))
    tau_m = (p.cohesion + sigma_m * np.tan(np.radians(phi))) * (-np.expm1(-j_m / p.shear_modulus))
    ic = (4.0 / theta1) * np.cos(half) * (1.0 - np.cos(half))
    is_ = (2.0 / theta1) * (2.0 * np.sin(half) - np.sin(theta1))
    force_normal = w.radius * w.width * sigma_m * ic + w.shear_radius * w.width * tau_m * is_
    torque = w.shear_radius**2 * w.width * tau_m * theta1 / 2.0
    return force_normal, torque


def solve_sinkage(
    load,
    N,
    phi_degrees,
    slip,
    wheel: WheelParams | None = None,
    soil: SoilParams | None = None,
    z_min: float = 1e-12,
) -> np.ndarray:
    """Sinkage z [m] at which the model's F_N equals the wheel load (...) [N]: a vectorised bracketing root finder.

    Bisection on log z between ``z_min`` and the wheel radius (where theta1 = 90 deg), to a relative
    width of 1e-14; F_N rises with z, so the bracket holds for any positive load the wheel can carry.
    A load outside [F_N(z_min), F_N(r)] is a CtemError naming the first sample at fault.
    """
    w = wheel or WheelParams()
    W, N_, phi_, s_ = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (load, N, phi_degrees, slip)))
    _check_finite("load", W)
    lo = np.full(W.shape, np.log(z_min))
    hi = np.full(W.shape, np.log(w.radius))
    f_lo = forward(N_, phi_, s_, np.exp(lo), w, soil)[0] - W
    f_hi = forward(N_, phi_, s_, np.exp(hi), w, soil)[0] - W
    bad = ~((f_lo <= 0.0) & (f_hi >= 0.0))
    if bad.any():
        i = np.argwhere(bad)[0]
        i = tuple(int(k) for k in i)
        raise CtemError(
            f"load: no sinkage in ({z_min:g}, {w.radius}] m carries a load of {W[i]!r} N at {i} "
            f"(N={N_[i]!r}, phi={phi_[i]!r} deg, slip={s_[i]!r}; the model gives {f_lo[i] + W[i]:.6g} to "
            f"{f_hi[i] + W[i]:.6g} N)"
        )
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        f_mid = forward(N_, phi_, s_, np.exp(mid), w, soil)[0] - W
        below = f_mid < 0.0
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
        if np.all(hi - lo < 1e-14):
            break
    return np.exp(0.5 * (lo + hi))
