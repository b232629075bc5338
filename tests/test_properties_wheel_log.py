"""Wheel logs in the recording format (/wheels) and the CSV importer."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from ctem.errors import CtemError
from ctem.io.wheels import (
    WheelChannels,
    WheelLog,
    read_wheels,
    read_wheels_csv,
    write_wheels,
    write_wheels_csv,
)
from ctem.terramech import WheelParams


def _log(m: int = 50, truth: bool = True) -> WheelLog:
    rng = np.random.default_rng(0)
    stamp = 10.0 + np.arange(m) / 100.0
    wheels = {}
    for k, name in enumerate(("left", "right")):
        tr = {}
        if truth:
            tr = {
                "truth_N": rng.uniform(0.5, 1.5, m),
                "truth_phi": rng.uniform(20, 40, m),
                "truth_class": np.full(m, k, np.uint8),
            }
        wheels[name] = WheelChannels(
            force_normal=rng.normal(100, 2, m),
            torque=rng.normal(5, 0.1, m),
            omega=rng.normal(1.0, 0.01, m),
            sinkage=rng.normal(0.02, 0.001, m),
            truth=tr,
        )
    return WheelLog(stamp, wheels, source="test")


def _same(a: WheelLog, b: WheelLog) -> None:
    np.testing.assert_array_equal(a.stamp, b.stamp)
    assert a.names == b.names
    for n in a.names:
        for c in ("force_normal", "torque", "omega", "sinkage"):
            np.testing.assert_array_equal(getattr(a.wheels[n], c), getattr(b.wheels[n], c))
        assert set(a.wheels[n].truth) == set(b.wheels[n].truth)
        for k in a.wheels[n].truth:
            np.testing.assert_array_equal(a.wheels[n].truth[k], b.wheels[n].truth[k])
        np.testing.assert_array_equal(a.contact_points[n], b.contact_points[n])


def test_hdf5_round_trip_with_units_and_geometry(tmp_path):
    log = _log()
    log.wheel = WheelParams(radius=0.13, width=0.12, lug_height=0.008, shear_radius=0.134)
    p = tmp_path / "w.h5"
    with h5py.File(p, "w") as f:
        write_wheels(f, log)
    with h5py.File(p, "r") as f:
        assert f["wheels/left/torque"].attrs["units"] == "N m"
        assert f["wheels/right/truth_phi"].attrs["units"] == "deg"
        assert list(f["wheels"].attrs["names"]) == ["left", "right"]
        back = read_wheels(f)
    _same(log, back)
    assert back.wheel == log.wheel
    assert back.track == pytest.approx(0.5)
    np.testing.assert_array_equal(back.contact_points["left"], [0, 0.25, 0])
    with h5py.File(tmp_path / "empty.h5", "w") as f:
        assert read_wheels(f) is None


def test_recording_writer_and_reader_carry_wheel_logs(tmp_path):
    from ctem.io.recording import CameraInfo, Recording, RecordingWriter

    info = CameraInfo(K=np.array([[10.0, 0, 3.5], [0, 10.0, 3.5], [0, 0, 1]]), width=8, height=8)
    log = _log()
    with RecordingWriter(tmp_path / "rec.h5", "t0", info) as w:
        w.add_frame(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8), np.uint16), 0.0)
        w.set_mocap(np.array([0.0, 1.0]), np.array([[0, 0, 0, 0, 0, 0, 1.0]] * 2))
        w.set_wheels(log)
    with Recording(tmp_path / "rec.h5") as r:
        _same(log, r.wheels())


def test_validation_names_the_dataset_and_index(tmp_path):
    log = _log()
    log.wheels["right"].omega[7] = np.nan
    with h5py.File(tmp_path / "a.h5", "w") as f, pytest.raises(CtemError, match=r"/wheels/right/omega\[7\]"):
        write_wheels(f, log)
    log = _log()
    log.stamp[3] = log.stamp[2]
    with h5py.File(tmp_path / "b.h5", "w") as f, pytest.raises(CtemError, match=r"/wheels/stamp\[3\].*increasing"):
        write_wheels(f, log)
    log = _log()
    log.wheels["left"].sinkage = log.wheels["left"].sinkage[:-1]
    with h5py.File(tmp_path / "c.h5", "w") as f, pytest.raises(CtemError, match=r"/wheels/left/sinkage: expected"):
        write_wheels(f, log)


def test_reader_rejects_a_tampered_file(tmp_path):
    p = tmp_path / "w.h5"
    with h5py.File(p, "w") as f:
        write_wheels(f, _log())
    with h5py.File(p, "a") as f:
        f["wheels/left/force_normal"][5] = np.inf
    with h5py.File(p, "r") as f, pytest.raises(CtemError, match=r"w.h5: /wheels/left/force_normal\[5\]"):
        read_wheels(f)
    with h5py.File(p, "a") as f:
        del f["wheels"].attrs["clock"]
    with h5py.File(p, "r") as f, pytest.raises(CtemError, match="clock"):
        read_wheels(f)


def test_csv_round_trip_and_errors(tmp_path):
    log = _log(20)
    p = tmp_path / "w.csv"
    write_wheels_csv(p, log)
    back = read_wheels_csv(p)
    _same(log, back)
    lines = p.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("# a comment\n" + "\n".join(lines[:3] + [lines[3].replace(lines[3].split(",")[2], "abc", 1)]) + "\n")
    with pytest.raises(CtemError, match=r"bad.csv: line 5, column 'left_torque': 'abc' is not a number"):
        read_wheels_csv(bad)
    missing = tmp_path / "missing.csv"
    missing.write_text("stamp,front_force_normal,front_torque,front_omega\n0,1,2,3\n")
    with pytest.raises(CtemError, match="front_sinkage"):
        read_wheels_csv(missing)
    unknown = tmp_path / "unknown.csv"
    unknown.write_text("stamp,front_force_normal,front_torque,front_omega,front_sinkage\n0,1,2,3,0.01\n")
    with pytest.raises(CtemError, match="needs a contact point"):
        read_wheels_csv(unknown)
    ok = read_wheels_csv(unknown, contact_points={"front": np.array([0.3, 0, 0])})
    assert ok.names == ["front"]
    nan = tmp_path / "nan.csv"
    nan.write_text("stamp,left_force_normal,left_torque,left_omega,left_sinkage\n0,1,2,3,0.01\n0.01,nan,2,3,0.01\n")
    with pytest.raises(CtemError, match=r"line 3, column 'left_force_normal': value is not finite"):
        read_wheels_csv(nan)
