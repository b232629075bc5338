"""Slip (eq. 10) and the steady-state filter."""

from __future__ import annotations

import numpy as np
import pytest

from ctem.errors import CtemError
from ctem.terramech import WheelParams, slip, steady_mask, window_slope

RS = WheelParams().shear_radius


def test_slip_formula_and_clipping():
    omega = np.array([2.0, 2.0, 2.0, 2.0, -2.0])
    v = np.array([RS * 2.0 * 0.75, RS * 2.0, RS * 2.0 * 1.2, -0.1, -RS * 2.0 * 0.5])
    s = slip(omega, v)
    np.testing.assert_allclose(s, [0.25, 0.0, 0.0, 1.0, 0.5], atol=1e-15)


def test_slip_undefined_at_zero_omega():
    with pytest.raises(CtemError, match="omega is zero at 1 sample"):
        slip(np.array([1.0, 0.0]), np.array([0.1, 0.1]))
    with pytest.raises(CtemError, match="velocity has 1 non-finite"):
        slip(np.array([1.0, 1.0]), np.array([0.1, np.nan]))


def test_window_slope_is_the_least_squares_slope():
    t = np.arange(0, 3, 0.01)
    y = 0.3 * t + 0.2 * np.sin(t)
    got = window_slope(t, y, 0.5)
    i = 150
    sel = np.abs(t - t[i]) <= 0.25 + 1e-12
    expect = np.polyfit(t[sel], y[sel], 1)[0]
    assert got[i] == pytest.approx(expect, rel=1e-6)


def _log():
    t = np.arange(0, 10, 0.01)
    v = np.full(t.size, 0.1)
    ramp = (t >= 4.0) & (t < 5.0)
    v[ramp] = 0.1 + 0.1 * (t[ramp] - 4.0)  # 0.1 m/s^2 for a second
    v[t >= 5.0] = 0.2
    omega = v / (RS * 0.9)
    classes = np.where(t < 7.0, 0, 2)
    return t, v, omega, classes


def test_steady_filter_drops_accelerations_junctions_and_gaps():
    t, v, omega, classes = _log()
    res = steady_mask(t, v, omega, classes=classes, window=0.5, max_accel=0.05, junction_margin=0.15)
    keep = res.keep
    # acceleration: the ramp (and the half-window around its ends, partially) is discarded
    assert not keep[(t > 4.1) & (t < 4.9)].any()
    assert keep[(t > 1.0) & (t < 3.5)].all()
    # junction at t = 7 s, speed 0.2 m/s: 0.15 m = 0.75 s either side
    assert not keep[(t > 6.3) & (t < 7.7)].any()
    assert keep[(t > 7.8) & (t < 9.7)].all()
    assert res.discarded["terrain junction"] == int(np.sum(np.abs(t - 6.995) <= 0.75 + 1e-9))
    assert res.discarded["gap in the log"] == 0
    # a gap: remove 0.5 s of samples
    cut = (t > 2.0) & (t < 2.5)
    res2 = steady_mask(t[~cut], v[~cut], omega[~cut], classes=classes[~cut])
    tt = t[~cut]
    assert res2.discarded["gap in the log"] == int(np.sum((tt >= 2.0 - 0.25 - 1e-9) & (tt <= 2.5 + 0.25 + 1e-9)))
    assert not res2.keep[(tt > 1.8) & (tt < 2.7)].any()
    assert sum(res2.discarded.values()) == int((~res2.keep).sum())


def test_steady_filter_rejects_unordered_stamps():
    t = np.array([0.0, 0.01, 0.01, 0.03])
    with pytest.raises(CtemError, match="strictly increasing at index 2"):
        steady_mask(t, np.ones(4), np.ones(4))
