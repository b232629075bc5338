"""Camera-mocap clock offset from depth consistency, on small synthetic yards with a known offset."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.layout import Collection
from ctem.io.recording import Recording, RecordingWriter
from ctem.io.schema import read_json
from ctem.labels import clock
from ctem.labels.clock import ClockOffsetParams, estimate_clock_offset, smooth_mocap, store_clock_offset
from ctem.labels.clock import run as clock_run
from ctem.stage import ParamError
from ctem.synth.generate import SynthParams, synth_collection

FRAMES, H, W = 48, 135, 240  # 9.6 s of driving at 5 Hz: enough changes of motion to pin the offset
TOL = 0.005  # s: the acceptance bar


def _synth(root: Path, offset: float, sensor: str = "ideal") -> Path:
    """The estimator on its own: the ideal sensor (the realistic one's calibration error, see the last test, is
    partly absorbed by a time shift while the rover turns)."""
    synth_collection(root, params=SynthParams(1, FRAMES, H, W, key_every=12, clock_offset=offset, sensor=sensor))
    return root


@pytest.fixture(scope="module")
def yard40(tmp_path_factory) -> Path:
    """A yard whose camera clock lags mocap by 40 ms (never written to)."""
    return _synth(tmp_path_factory.mktemp("clock") / "y40", 0.04)


@pytest.fixture(scope="module")
def yard0(tmp_path_factory) -> Path:
    """A separately drawn yard with no offset (never written to)."""
    return _synth(tmp_path_factory.mktemp("clock") / "y0", 0.0)


@pytest.fixture(scope="module")
def shifted0(yard40, tmp_path_factory) -> Path:
    """The 40 ms yard with its camera stamps corrected by +40 ms: a zero-offset recording (stamps = capture
    times, as synth writes with no offset) of the same frames."""
    root = tmp_path_factory.mktemp("clock") / "s0"
    shutil.copytree(yard40, root)
    path = _rec_path(root)
    path.unlink()
    with Recording(_rec_path(yard40)) as rec, RecordingWriter(path, rec.trial, rec.info, source="shifted") as w:
        for i in range(rec.num_frames):
            w.add_frame(rec.color(i), rec.depth_raw(i), float(rec.stamps[i]) + 0.04)
        w.set_mocap(rec.mocap_stamps, rec.mocap_poses)
    return root


def _rec_path(root: Path) -> Path:
    return Collection.open(root).trial("trial_000").recording_path


def _true_offset(path: Path) -> float:
    with Recording(path) as rec:
        return float(json.loads(rec.attrs["root"]["source"])["true_clock_offset"])


def test_recovers_a_40_ms_offset_within_5_ms(yard40):
    path = _rec_path(yard40)
    assert _true_offset(path) == pytest.approx(0.04)
    with Recording(path) as rec:
        assert rec.info.clock_offset == 0.0  # the recording does not know it
        est = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.2))
    assert abs(est.offset - 0.04) < TOL, clock.describe(est)
    # the frames agree better at the estimate than at the stored (wrong) offset
    assert est.consistency > est.consistency_at_stored
    assert not est.at_edge
    # the jackknife over the 120 frame pairs is conservative: about 6 ms where the error itself is 0.5 ms
    assert 0 < est.stderr < 2 * TOL
    lo, hi = est.interval95
    assert lo < 0.04 < hi
    assert est.search == (-0.2, 0.2)
    assert len(est.frames) == FRAMES


def test_no_offset_is_found_as_zero_within_5_ms(shifted0):
    with Recording(_rec_path(shifted0)) as rec:
        est = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.2))
    assert abs(est.offset) < TOL, clock.describe(est)
    assert est.consistency >= est.consistency_at_stored - 1e-9


@pytest.mark.slow
def test_no_offset_is_found_as_zero_within_5_ms_on_a_separate_yard(yard0):
    with Recording(_rec_path(yard0)) as rec:
        est = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.2))
    assert abs(est.offset) < TOL, clock.describe(est)


def test_same_seed_same_estimate_and_search_is_centred_on_the_stored_offset(yard40, tmp_path):
    root = tmp_path / "c"
    shutil.copytree(yard40, root)
    path = _rec_path(root)
    with Recording(path) as rec:
        a = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.05, points=800))
        b = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.05, points=800))
    assert a.offset == b.offset and np.array_equal(a.grid_scores, b.grid_scores)
    store_clock_offset(path, 0.1)
    with Recording(path) as rec:
        c = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.05, points=800))
    assert c.search == pytest.approx((0.05, 0.15))
    assert c.at_edge  # the truth (0.04) lies below the window: the estimator says so
    assert c.offset == pytest.approx(0.05, abs=0.0026)


def test_cli_store_writes_the_offset_into_a_copy_and_renames_it(yard40, tmp_path):
    root = tmp_path / "c"
    shutil.copytree(yard40, root)
    path = _rec_path(root)
    with h5py.File(path, "r") as f:
        before = {k: f[k][()] for k in ("camera/color", "camera/depth", "camera/stamp", "mocap/pose")}
    assert main(["-q", "estimate-clock-offset", str(root), "--trial", "trial_000", "--points", "1500",
                 "--store"]) == 0
    with Recording(path) as rec:
        assert abs(rec.info.clock_offset - 0.04) < TOL
        poses = rec.camera_poses()  # the stored offset is used by every consumer
    with h5py.File(path, "r") as f:
        for k, v in before.items():
            assert np.array_equal(f[k][()], v), k
    report = read_json(path.parent / "clock_offset.json", "clock_offset")
    assert report["stored"] and report["offset_s"] == pytest.approx(rec.info.clock_offset)
    assert report["previous_offset_s"] == 0.0 and len(report["curve"]["offset_s"]) == 41
    assert (path.parent / "clock_offset.png").stat().st_size > 1000
    assert poses.shape == (FRAMES, 4, 4)
    assert [p.name for p in path.parent.iterdir() if p.name.startswith(".")] == []


def test_store_failure_leaves_the_recording_untouched(yard40, tmp_path, monkeypatch):
    root = tmp_path / "c"
    shutil.copytree(yard40, root)
    path = _rec_path(root)
    original = path.read_bytes()

    def half_write(tmp, offset):  # the copy is damaged, then the disk fails
        with open(tmp, "r+b") as f:
            f.truncate(1000)
        raise OSError("disk full")

    monkeypatch.setattr(clock_run, "set_clock_offset", half_write)
    with pytest.raises((OSError, CtemError), match="disk full"):  # ctem.io.atomic names the file: a CtemError
        store_clock_offset(path, 0.04)
    assert path.read_bytes() == original
    assert sorted(p.name for p in path.parent.iterdir()) == sorted(p.name for p in _rec_path(yard40).parent.iterdir())
    with pytest.raises(CtemError, match="non-finite"):
        store_clock_offset(path, float("nan"))
    assert path.read_bytes() == original


def test_propagate_labels_time_offset_auto_runs_the_estimator(yard40, tmp_path):
    root = tmp_path / "c"
    shutil.copytree(yard40, root)
    assert main(["-q", "propagate-labels", str(root), "--time-offset", "auto"]) == 0
    report = read_json(root / "trials" / "trial_000" / "propagation.json", "propagation")
    assert report["parameters"]["time_offset_source"] == "estimated"
    assert abs(report["parameters"]["time_offset"] - 0.04) < TOL
    with Recording(_rec_path(root)) as rec:
        assert rec.info.clock_offset == 0.0  # auto does not store


def test_bad_input_is_a_clear_error(yard40, tmp_path, capsys):
    with Recording(_rec_path(yard40)) as rec:
        with pytest.raises(ParamError, match="^search ") as e:
            estimate_clock_offset(rec, params=ClockOffsetParams(search=0.0))
        assert e.value.param == "search" and "--" not in str(e.value)
        with pytest.raises(CtemError, match="reach beyond the pose coverage"):
            # no frame has poses over a +-5 s window
            estimate_clock_offset(rec, params=ClockOffsetParams(search=5.0))
        for kw in ({"max_dt": float("nan")}, {"points": 5}, {"seed": -1}, {"max_frames": 2}):
            with pytest.raises(ParamError, match=f"^{next(iter(kw))} "):
                ClockOffsetParams(**kw)
    assert main(["-q", "estimate-clock-offset", str(tmp_path / "missing")]) == 1
    assert main(["-q", "estimate-clock-offset", str(tmp_path / "missing"), "--search", "0"]) == 1
    assert "error: --search must be >= 0.0001, got 0" in " ".join(capsys.readouterr().err.split())


def test_smoothing_keeps_lines_removes_noise_and_follows_a_sharp_bend():
    t = np.arange(0, 6, 1 / 120)
    bend = 0.32 * np.maximum(t - 3.0, 0) * np.exp(-2 * np.maximum(t - 3.0, 0))  # a kink at 3 s
    truth = np.stack([0.3 * t + 0.05 * np.sin(0.7 * t) + bend, 0.1 * t, 0.02 * np.sin(t)], 1)
    q = np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(0.1 * t), np.cos(0.1 * t)], -1)
    line = np.concatenate([np.stack([0.3 * t, 1 - 0.1 * t, 2 + 0 * t], 1), q], 1)
    assert np.abs(smooth_mocap(t, line) - line).max() < 1e-9
    noisy = np.concatenate([truth + np.random.default_rng(0).normal(0, 1e-3, truth.shape), q], 1)
    err = smooth_mocap(t, noisy)[:, :3] - truth
    assert np.sqrt(np.mean(err**2)) < 0.3e-3  # noise std 1 mm
    one = np.stack([make_smoothing_spline(t, noisy[:, c])(t) for c in range(3)], 1) - truth  # one penalty
    near = np.abs(t - 3.0) < 0.15
    assert np.sqrt(np.mean(err[near] ** 2)) < np.sqrt(np.mean(one[near] ** 2))


def test_spline_fit_is_the_smoothing_spline():
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 2, 90))
    y = np.sin(3 * t) + rng.normal(0, 0.01, 90)
    for lam in (1e-7, 1e-4, 1e-1):
        np.testing.assert_allclose(clock.spline_fit(t, y[:, None], lam)[:, 0],
                                   make_smoothing_spline(t, y, lam=lam)(t), atol=1e-10)


def test_with_a_realistic_sensor_the_95_percent_interval_still_holds_the_offset(tmp_path):
    """A body-to-camera rotation error of 0.1-0.3 deg looks like a time shift while the rover yaws (0.3 deg at
    15 deg/s is 20 ms): the estimate moves, but its interval widens to hold the truth."""
    path = _rec_path(_synth(tmp_path / "real40", 0.04, sensor="realistic"))
    with Recording(path) as rec:
        est = estimate_clock_offset(rec, params=ClockOffsetParams(search=0.2))
    lo, hi = est.interval95
    assert lo <= 0.04 <= hi, clock.describe(est)
    assert est.stderr < 0.05
