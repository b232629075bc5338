"""The realistic RGB-D sensor of the yard: each artefact at its documented magnitude; ideal stays as it was."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.geometry.camera import PinholeCamera
from ctem.synth import sensors

CAM = PinholeCamera(np.array([[690.0, 0, 479.5], [0, 690.0, 269.5], [0, 0, 1]]), 960, 540)


def test_draws_are_within_their_documented_ranges():
    for seed in range(20):
        s = sensors.RealisticSensor.draw(np.random.default_rng(seed), CAM.fx)
        assert 0.015 <= s.T_color_depth[0, 3] <= 0.050
        ang = np.linalg.norm(Rotation.from_matrix(s.T_color_depth_believed[:3, :3]).as_rotvec())
        assert ang * CAM.fx == np.float64(ang * CAM.fx) and abs(ang * CAM.fx - 1.0) < 1e-9  # 1 px of misregistration
        assert 0.002 <= s.exposure_skew <= 0.005
        E = s.T_body_camera_error
        assert 0.002 - 1e-12 <= np.linalg.norm(E[:3, 3]) <= 0.005 + 1e-12
        deg = np.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))
        assert 0.1 - 1e-9 <= deg <= 0.3 + 1e-9


def test_registration_moves_depth_edges_by_the_calibration_error():
    H, W = CAM.height, CAM.width
    mm = np.full((H, W), 2000, np.uint16)
    mm[:, 400:] = 3000  # a vertical depth edge
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, 1.0 / CAM.fx, 0.0]).as_matrix()  # 1 px about y
    out = sensors.register_depth(mm, CAM, T)
    row = out[H // 2].astype(int)
    edge = int(np.argmax(row == 3000))
    assert edge in (401, 402)  # the edge moved one pixel (rounding: +-1)
    assert np.all(np.abs(out[:, 10:390].astype(int) - 2000) <= 3)  # no cracks on a plane (z changes by mm)


def test_mixed_pixels_on_occluding_edges_only():
    H, W = 60, 80
    z = np.full((H, W), 3.0, np.float32)
    z[:, :40] = 1.0
    out, mixed = sensors.mix_edges(z, np.random.default_rng(0))
    cols = np.flatnonzero(mixed.any(0))
    assert set(cols) <= {38, 39, 40, 41}  # a band of about two pixels along the edge
    assert 0.3 < mixed[:, 39:41].mean() < 0.7  # MIXED_SHARE of the edge pixels
    assert np.all((out[mixed] >= 1.0) & (out[mixed] <= 3.0))
    assert np.array_equal(out[~mixed], z[~mixed])


def test_realistic_trial_depth_differs_from_ideal_and_ideal_is_unchanged(tmp_path):
    from ctem.io.classes import default_ctem
    from ctem.synth.generate import make_trial, render_frame

    ideal = make_trial(5, 0, 3, 54, 96, default_ctem())
    real = make_trial(5, 0, 3, 54, 96, default_ctem(), sensor="realistic")
    ci, di, li = render_frame(ideal, 1, 5, 0)
    cr, dr, lr = render_frame(real, 1, 5, 0)
    assert np.array_equal(ci, cr) and np.array_equal(li, lr)  # colour and truth are the same
    both = (di > 0) & (dr > 0)
    assert both.mean() > 0.5 and not np.array_equal(di, dr)
    # the colour camera's depth and the registered depth agree to the noise on the smooth ground
    rel = np.abs(di[both].astype(float) - dr[both]) / di[both]
    assert np.median(rel) < 0.05  # at 96x54 one pixel of misregistration on the sloping ground is ~2 %


def test_cli_sensor_option_is_recorded_and_checked(tmp_path):
    import json

    import h5py
    from conftest import run_ctem

    from ctem.cli import main

    for sensor in ("realistic", "ideal"):  # in this process; the refusal below runs the real command
        out = tmp_path / sensor
        assert main(["-q", "synth", str(out), "--trials", "1", "--frames", "2", "--height", "36", "--width", "64",
                     "--sensor", sensor]) == 0
        with h5py.File(out / "trials" / "trial_000" / "recording.h5", "r") as f:
            source = json.loads(f.attrs["source"])
        assert source.get("sensor", "ideal") == sensor
        if sensor == "realistic":  # the truth the recording does not know is kept beside it
            assert 0.015 <= source["depth_baseline"] <= 0.050 and 0.002 <= source["exposure_skew"] <= 0.005
    bad = run_ctem("synth", tmp_path / "bad", "--trials", "1", "--frames", "2", "--sensor", "perfect")
    assert bad.returncode != 0 and "Traceback" not in bad.stderr
    assert "--sensor" in bad.stderr and "realistic" in bad.stderr
    assert not (tmp_path / "bad").exists()
