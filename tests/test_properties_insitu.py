"""In-situ estimates from a wheel log and mocap: bad samples are skipped with a count, never a NaN out."""

from __future__ import annotations

import numpy as np
import pytest
from properties_fakes import CheckerYard, WavyPath

from ctem.geometry.se3 import to_quat_trans
from ctem.geometry.trajectory import PoseTrajectory
from ctem.io.classes import default_ctem
from ctem.io.wheels import WheelChannels, WheelLog
from ctem.properties.insitu import (
    AGAINST_REASON,
    LOAD_REASON,
    POSE_REASON,
    TURN_REASON,
    estimate_in_situ,
)
from ctem.synth.wheels import simulate_wheels


def _mocap(path, t0, t1, drop=None):
    t = np.arange(t0, t1, 1 / 120)
    if drop is not None:
        t = t[(t < drop[0]) | (t > drop[1])]
    return PoseTrajectory(t, to_quat_trans(path.pose(t)))


@pytest.fixture(scope="module")
def sim():
    path = WavyPath(duration=30.0)
    log = simulate_wheels(CheckerYard(cell=1.0), path, default_ctem(), np.random.default_rng(2), t0=0.1, t1=29.9)
    return path, log


def _copy(log: WheelLog, keep=None) -> WheelLog:
    sel = slice(None) if keep is None else keep
    wheels = {
        n: WheelChannels(ch.force_normal[sel].copy(), ch.torque[sel].copy(), ch.omega[sel].copy(),
                         ch.sinkage[sel].copy(), {k: v[sel].copy() for k, v in ch.truth.items()})
        for n, ch in log.wheels.items()
    }
    return WheelLog(log.stamp[sel].copy(), wheels, log.contact_points, log.wheel)


def test_clean_log_estimates_match_truth(sim):
    path, log = sim
    cls = {n: log.wheels[n].truth["truth_class"] for n in log.names}
    res = estimate_in_situ(log, _mocap(path, 0.0, 30.0), cls)
    for s in res.values():
        tr = s.truth
        assert s.ok.mean() > 0.5
        assert np.isfinite(s.N[s.ok]).all() and np.isfinite(s.phi[s.ok]).all()
        # slip from mocap and omega agrees with the simulated slip
        assert np.median(np.abs(s.slip[s.ok] - tr["truth_slip"][s.ok])) < 0.01
        assert np.median(np.abs(s.N[s.ok] - tr["truth_N"][s.ok])) < 0.02
        assert np.median(np.abs(s.phi[s.ok] - tr["truth_phi"][s.ok])) < 1.5
        assert sum(s.skipped.values()) == int((~s.ok).sum())


def _clean_stretch(sim, wheel, n, start):
    """First index >= start of n consecutive samples that a clean estimate keeps."""
    path, log = sim
    ok = estimate_in_situ(log, _mocap(path, 0.0, 30.0))[wheel].ok
    run = np.convolve(ok.astype(int), np.ones(n, int), "valid")
    return int(start + np.argmax(run[start:] == n))


def test_negative_loads_zero_omega_gaps_and_missing_poses_are_counted(sim):
    path, log = sim
    bad = _copy(log)
    left = bad.wheels["left"]
    left.force_normal[1000:1010] = -5.0
    left.omega[1200:1220] = 0.0  # slip undefined
    left.omega[1300:1305] = -left.omega[1300:1305]  # spinning backwards while the rover drives forwards
    # a 0.5 s gap in the wheel log, where the left wheel is on a terrain whose samples are otherwise usable
    g = _clean_stretch(sim, "left", 200, start=1500)
    keep = np.ones(len(bad), bool)
    keep[g + 75 : g + 125] = False
    bad = _copy(bad, keep)
    traj = _mocap(path, 0.0, 30.0, drop=(25.0, 25.5))  # and a 0.5 s gap in mocap
    res = estimate_in_situ(bad, traj)
    s = res["left"]
    assert s.skipped[LOAD_REASON] == 10
    assert s.skipped[TURN_REASON] == 20
    assert s.skipped[POSE_REASON] >= 45
    assert s.skipped["gap in the log"] >= 50
    near = np.abs(bad.stamp - log.stamp[g + 100]) < 0.5
    assert not s.ok[near].any()
    # a wheel spinning backwards while the rover drives forwards: slip undefined
    assert s.skipped[AGAINST_REASON] == 5 and not s.ok[1300:1305].any()
    assert not s.ok[1000:1010].any() and not s.ok[1200:1220].any()
    assert np.isfinite(s.N[s.ok]).all() and np.isfinite(s.phi[s.ok]).all()
    assert sum(s.skipped.values()) == int((~s.ok).sum())
    # the right wheel is untouched except for the gaps
    assert res["right"].skipped[LOAD_REASON] == 0
