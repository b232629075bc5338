"""Dominant-parameter estimator (eq. 6, corrected f2) against the forward model, and the forward model
against a direct quadrature of its linearised stress distributions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from ctem.errors import CtemError
from ctem.terramech import (
    SoilParams,
    WheelParams,
    dominant_invalid,
    estimate_dominant,
    forward,
    solve_sinkage,
)

W = WheelParams()
P = SoilParams()


def _grid():
    N, phi, s, z = np.meshgrid(
        np.linspace(0.1, 1.6, 7),
        np.linspace(20.0, 60.0, 6),
        np.linspace(0.0, 0.6, 5),
        np.linspace(1e-3, 40e-3, 9),
        indexing="ij",
    )
    rng = np.random.default_rng(3)
    n = 4000
    extra = (rng.uniform(0.1, 1.6, n), rng.uniform(20, 60, n), rng.uniform(0, 0.6, n), rng.uniform(1e-3, 40e-3, n))
    return [np.concatenate([a.ravel(), e]) for a, e in zip((N, phi, s, z), extra, strict=True)]


def _eq6_literal(F, M, s, z, typo: bool):
    """Eq. 6 exactly as printed (unscaled exponentials), with the printed f2 or the corrected one."""
    r, b, rs, K, c = W.radius, W.width, W.shear_radius, P.shear_modulus, P.cohesion
    t1 = np.arccos(1 - z / r)
    t1p = np.arccos((r - z) / rs)
    h = t1 / 2
    f1 = F * t1**2 * rs + 4 * M * np.sin(t1) - 8 * M * np.sin(h)
    e1 = np.exp(rs * (s * np.sin(t1p) + np.sin(h) + t1p) / K)
    if typo:
        e2 = np.exp(rs * (2 * s * np.sin(h) + s * np.sin(t1p) + t1) / (2 * K))
    else:
        e2 = np.exp(rs * (2 * s * np.sin(h) + 2 * np.sin(t1p) + t1) / (2 * K))
    f2 = e1 - e2
    N = (np.log(f1) - np.log(4 * r * t1 * rs * (P.k_c + P.k_phi * b) * np.cos(h) * (1 - np.cos(h)))) / np.log(
        r * (np.cos(h) - np.cos(t1))
    )
    phi = np.arctan(
        -2 * r * np.sin(h) * np.sin(t1) * (b * c * rs**2 * t1 * f2 - 2 * M * e1) / (rs * f1 * f2 * (np.cos(h) + 1))
    )
    return N, np.degrees(phi)


def test_round_trip_recovers_N_and_phi_to_1e_6():
    N, phi, s, z = _grid()
    F, M = forward(N, phi, s, z)
    N_est, phi_est = estimate_dominant(F, M, s, z)
    assert np.max(np.abs(N_est - N)) < 1e-6
    assert np.max(np.abs(phi_est - phi)) < 1e-6


def test_literal_eq6_with_corrected_f2_round_trips_and_printed_typo_does_not():
    N, phi, s, z = _grid()
    F, M = forward(N, phi, s, z)
    N_ok, phi_ok = _eq6_literal(F, M, s, z, typo=False)
    assert np.max(np.abs(N_ok - N)) < 1e-6
    assert np.max(np.abs(phi_ok - phi)) < 1e-6
    _, phi_typo = _eq6_literal(F, M, s, z, typo=True)
    err = np.abs(phi_typo - phi)
    assert np.nanmax(err) > 30.0  # the printed f2 is far off (NOTES: up to ~149 deg)
    assert np.mean(err > 1e-6) > 0.9


def test_kpa_instead_of_pa_shifts_N():
    """Table III in kPa mixed with forces in N gives a visibly wrong N (NOTES section 3)."""
    N, phi, s, z = 1.2, 35.0, 0.2, 0.02
    F, M = forward(N, phi, s, z)
    N_kpa, _ = estimate_dominant(F, M, s, z, soil=SoilParams(k_c=100.0, k_phi=1400.0, cohesion=1.0))
    assert abs(N_kpa - N) > 1.0


def _triangle(theta, peak, theta1):
    tm = theta1 / 2
    return np.where(theta <= tm, peak * theta / tm, peak * (theta1 - theta) / (theta1 - tm))


@pytest.mark.parametrize("N,phi,s,z", [(1.36, 29.6, 0.1, 0.03), (0.5, 45.0, 0.4, 0.005), (1.6, 20.0, 0.0, 0.04)])
def test_forward_matches_quadrature_of_stress_distributions(N, phi, s, z):
    r, b, rs = W.radius, W.width, W.shear_radius
    t1 = np.arccos(1 - z / r)
    t1p = np.arccos((r - z) / rs)
    z_m = r * (np.cos(t1 / 2) - np.cos(t1))
    sigma_m = (P.k_c / b + P.k_phi) * z_m**N
    j_m = rs * ((t1p - t1 / 2) - (1 - s) * (np.sin(t1p) - np.sin(t1 / 2)))
    tau_m = (P.cohesion + sigma_m * np.tan(np.radians(phi))) * (1 - np.exp(-j_m / P.shear_modulus))
    opts = {"points": [t1 / 2], "epsabs": 0, "epsrel": 1e-12}
    fn = r * b * quad(lambda t: _triangle(t, sigma_m, t1) * np.cos(t), 0, t1, **opts)[0]
    fn += rs * b * quad(lambda t: _triangle(t, tau_m, t1) * np.sin(t), 0, t1, **opts)[0]
    mr = rs**2 * b * quad(lambda t: _triangle(t, tau_m, t1), 0, t1, **opts)[0]
    F, M = forward(N, phi, s, z)
    assert F == pytest.approx(fn, rel=1e-10)
    assert M == pytest.approx(mr, rel=1e-10)


def test_solve_sinkage_carries_the_load():
    rng = np.random.default_rng(1)
    N = rng.uniform(0.1, 1.6, 200)
    phi = rng.uniform(20, 60, 200)
    s = rng.uniform(0, 0.6, 200)
    load = rng.uniform(20, 300, 200)
    z = solve_sinkage(load, N, phi, s)
    F, _ = forward(N, phi, s, z)
    np.testing.assert_allclose(F, load, rtol=1e-9)
    # a softer soil (larger N) sinks deeper under the same load
    assert solve_sinkage(100.0, 1.4, 30.0, 0.1) > solve_sinkage(100.0, 0.9, 30.0, 0.1) > 0.0


def test_solve_sinkage_rejects_a_load_no_sinkage_carries():
    with pytest.raises(CtemError, match="load"):
        solve_sinkage(np.array([100.0, -5.0]), 1.0, 30.0, 0.1)


def test_estimator_names_bad_samples_and_validity_masks_count_them():
    F = np.array([100.0, np.nan, 100.0, 100.0, 1e-3])
    M = np.array([5.0, 5.0, 5.0, 5.0, 50.0])
    s = np.array([0.1, 0.1, 1.5, 0.1, 0.1])
    z = np.array([0.03, 0.03, 0.03, 0.0, 0.03])
    bad = dominant_invalid(F, M, s, z)
    counts = {k: int(v.sum()) for k, v in bad.items()}
    assert counts == {
        "non-finite input": 1,
        "sinkage outside (min_sinkage, r]": 1,
        "slip outside [0, 1]": 1,
        "no bearing stress left (f1 <= 0)": 1,
        "no shear displacement (j_m <= 0)": 0,
    }
    with pytest.raises(CtemError, match="non-finite input, first at index 1"):
        estimate_dominant(F, M, s, z)
    ok = ~np.any(list(bad.values()), axis=0)
    N, phi = estimate_dominant(F[ok], M[ok], s[ok], z[ok])
    assert np.isfinite(N).all() and np.isfinite(phi).all()


def test_table_iii_defaults_in_si_units():
    assert (W.radius, W.width, W.lug_height, W.shear_radius) == (0.14, 0.15, 0.01, 0.145)
    assert (P.k_c, P.k_phi, P.cohesion, P.shear_modulus) == (100e3, 1400e3, 1e3, 0.016)
