"""Synthetic wheel logs: per-patch truth, the forward model at the wheel's load and slip, noise, 100 Hz."""

from __future__ import annotations

import numpy as np
import pytest
from properties_fakes import CheckerYard, WavyPath

from ctem.errors import CtemError
from ctem.io.classes import default_ctem
from ctem.io.wheels import validate_log
from ctem.synth.wheels import simulate_wheels
from ctem.terramech import estimate_dominant, forward, steady_mask


@pytest.fixture(scope="module")
def sim():
    classes = default_ctem()
    yard, path = CheckerYard(), WavyPath(duration=20.0)
    log = simulate_wheels(yard, path, classes, np.random.default_rng(5))
    return classes, yard, path, log


def test_log_is_100hz_valid_and_geometric(sim):
    _, _, path, log = sim
    validate_log(log, "sim")
    assert len(log) == 2001
    np.testing.assert_allclose(np.diff(log.stamp), 0.01, atol=1e-12)
    assert log.names == ["left", "right"]
    assert log.track == pytest.approx(0.5)
    np.testing.assert_array_equal(log.contact_points["left"], [0, 0.25, 0])


def test_truth_is_one_draw_per_patch_shared_by_both_wheels(sim):
    _, yard, path, log = sim
    T = path.pose(log.stamp)
    seen: dict[int, tuple[float, float]] = {}
    for name in log.names:
        pts = T[:, :3, 3] + np.einsum("nij,j->ni", T[:, :3, :3], log.contact_points[name])
        patch = yard.patch_at(pts[:, :2])
        tr = log.wheels[name].truth
        np.testing.assert_array_equal(tr["truth_class"], yard.class_at(pts[:, :2]))
        for p in np.unique(patch):
            sel = patch == p
            n_vals, phi_vals = np.unique(tr["truth_N"][sel]), np.unique(tr["truth_phi"][sel])
            assert n_vals.size == 1 and phi_vals.size == 1
            if p in seen:
                assert seen[p] == (n_vals[0], phi_vals[0])
            seen[p] = (n_vals[0], phi_vals[0])
    assert len(seen) >= 8


def test_steady_samples_obey_the_forward_model_within_noise(sim):
    _, _, _, log = sim
    for name in log.names:
        ch, tr = log.wheels[name], log.wheels[name].truth
        z = ch.sinkage
        F_model, M_model = forward(tr["truth_N"], tr["truth_phi"], tr["truth_slip"], np.clip(z, 1e-4, None))
        speed = ch.omega * 0.145 * (1 - tr["truth_slip"])
        keep = steady_mask(log.stamp, speed, ch.omega, classes=tr["truth_class"]).keep
        keep &= z > 1e-3
        N, phi = estimate_dominant(ch.force_normal[keep], ch.torque[keep], tr["truth_slip"][keep], z[keep])
        assert np.median(np.abs(N - tr["truth_N"][keep])) < 0.02
        assert np.median(np.abs(phi - tr["truth_phi"][keep])) < 1.5
        assert np.median(np.abs(ch.force_normal - tr["truth_load"])) < 1.5
        # the slip from the drive model stays in the estimator's range
        assert tr["truth_slip"].min() >= 0 and tr["truth_slip"].max() <= 0.6
        assert 0.02 < np.median(tr["truth_slip"]) < 0.3


def test_bedrock_sinks_micrometres_and_soil_centimetres(sim):
    classes, _, _, log = sim
    tr = log.wheels["left"].truth
    z = log.wheels["left"].sinkage
    soil = tr["truth_class"] == classes.id_of("soil")
    bedrock = tr["truth_class"] == classes.id_of("bedrock")
    assert np.median(z[soil]) > 0.015
    assert abs(np.median(z[bedrock])) < 0.001


def test_same_seed_same_log_and_background_is_refused():
    classes = default_ctem()
    a = simulate_wheels(CheckerYard(), WavyPath(duration=3.0), classes, np.random.default_rng(1))
    b = simulate_wheels(CheckerYard(), WavyPath(duration=3.0), classes, np.random.default_rng(1))
    for n in a.names:
        np.testing.assert_array_equal(a.wheels[n].torque, b.wheels[n].torque)
    with pytest.raises(CtemError, match="background.*cannot drive"):
        simulate_wheels(CheckerYard(bad_x=0.2), WavyPath(duration=3.0), classes, np.random.default_rng(1))
