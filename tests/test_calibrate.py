"""``ctem calibrate``: the camera-to-body extrinsic and the clock offset from the recording itself, checked on small
synthetic yards with a planted error whose truth is known, and on a real excerpt (7-Scenes)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import real_data
from scipy.spatial.transform import Rotation

from ctem.cli import main
from ctem.errors import CtemError
from ctem.io.classes import default_ctem
from ctem.io.layout import Collection
from ctem.io.recording import Recording, RecordingWriter
from ctem.io.schema import read_json
from ctem.labels.calibrate import CalibrateParams, calibrate_trials, correction, run_calibrate, store_calibration
from ctem.labels.calibrate import run as cal_run
from ctem.report.calibration import calibration_section
from ctem.synth.generate import SynthParams, make_trial, synth_collection, write_trial

FRAMES, H, W = 40, 135, 240
FAST = dict(points=400, max_pairs=60, jackknife=5)
"""Lighter sampling than the defaults: the tests stay fast."""


def _rec(root: Path, trial: str = "trial_000") -> Path:
    return Collection.open(root).trial(trial).recording_path


def _plant(path: Path, mm: float, deg: float, seed: int = 5) -> np.ndarray:
    """Store T_body_camera off by a random ``mm`` / ``deg`` (in the camera frame); return the true one."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    d *= mm / 1000.0 / np.linalg.norm(d)
    a = rng.normal(size=3)
    a *= np.radians(deg) / np.linalg.norm(a)
    E = np.eye(4)
    E[:3, :3] = Rotation.from_rotvec(a).as_matrix()
    E[:3, 3] = d
    with h5py.File(path, "r+") as f:
        T = np.array(f["camera"].attrs["T_body_camera"])
        f["camera"].attrs["T_body_camera"] = T @ E
    return T


def _truth(path: Path) -> tuple[np.ndarray, float]:
    with Recording(path) as rec:
        meta = json.loads(rec.attrs["root"]["source"])
    return np.asarray(meta.get("true_T_body_camera", np.eye(4))), float(meta["true_clock_offset"])


@pytest.fixture(scope="module")
def yard(tmp_path_factory) -> Path:
    """One ideal-sensor trial (turns, bumps), camera clock 30 ms behind mocap (never written to)."""
    root = tmp_path_factory.mktemp("cal") / "y"
    synth_collection(root, params=SynthParams(1, FRAMES, H, W, seed=4, key_every=FRAMES, clock_offset=0.03,
                                              sensor="ideal"))
    return root


def _copy(yard: Path, tmp_path: Path) -> Path:
    root = tmp_path / "coll"
    shutil.copytree(yard, root)
    return root


def _errors(cal, T_true: np.ndarray, offset: float) -> tuple[np.ndarray, float]:
    """(6,) error of the estimate against the truth (deg, mm; nan where not observable) and the offset's (ms)."""
    e = correction(T_true, cal.T_body_camera)
    e = np.where([p["observable"] for p in cal.parameters[:6]], e, np.nan)
    return e, (cal.clock_offset - offset) * 1000.0


def test_planted_error_of_20_mm_and_2_degrees_is_recovered(yard, tmp_path):
    root = _copy(yard, tmp_path)
    path = _rec(root)
    T_true = _plant(path, 20.0, 2.0)
    _, offset = _truth(path)
    report = run_calibrate(root, params=CalibrateParams(**FAST))
    cal = report.trials[0]
    err, off_err = _errors(cal, T_true, offset)
    before = correction(T_true, cal.T_body_camera_prior)
    assert np.degrees(np.linalg.norm(np.radians(before[:3]))) > 1.9  # the planted error
    rot, trans = err[:3], err[3:]
    assert np.sum(np.isfinite(rot)) == 3, cal.unobservable  # turns and bumps: every rotation is observable
    assert np.nanmax(np.abs(rot)) < 0.15, err
    assert np.nanmax(np.abs(trans)) < 5.0, err
    assert abs(off_err) < 3.0
    assert cal.consistency_after > cal.consistency_before
    # nothing stored without --store; the report and the picture are written
    with Recording(path) as rec:
        assert np.allclose(rec.info.T_body_camera, cal.T_body_camera_prior)
    saved = read_json(path.parent / "calibrate.json", "calibrate")
    assert saved["stored"] is False and saved["T_body_camera"]["estimate"] == cal.T_body_camera.tolist()
    assert (path.parent / "calibrate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the report's section: the table and the consistency; hostile strings escaped, no script
    problems: list[str] = []
    html = calibration_section(path.parent, problems)
    assert problems == [] and "rotation about body x" in html and f"{cal.consistency_after:.4f} after" in html
    saved["trial"] = "<script>alert(1)</script>"
    saved["unobservable"] = ["<img src=x onerror=alert(1)>"]
    (path.parent / "calibrate.json").write_text(json.dumps(saved))
    html = calibration_section(path.parent, problems)
    assert "<script" not in html and "<img src=x" not in html and "&lt;script&gt;" in html


def _planar_collection(root: Path, arc: bool = False) -> Path:
    """A one-trial collection whose body stays level (flat-ground poses: every rotation is about the body's
    vertical); with ``arc`` a steady arc (constant speed and turn rate)."""
    synth_collection(root, params=SynthParams(1, 2, H, W, seed=6, key_every=100, sensor="ideal"))
    trial = make_trial(6, 0, FRAMES, H, W, default_ctem(), 0.0, "ideal")
    trial.path.height_at = None
    if arc:
        t = trial.path.times
        yaw = 0.12 * t
        trial.path.yaw = yaw
        trial.path.xy = np.stack([4.0 + 1.6 * np.sin(yaw), 3.0 - 1.6 * np.cos(yaw)], -1)
    tmp = root / "build"
    write_trial(trial, tmp, 6, 0, 100)
    os.replace(tmp / "recording.h5", _rec(root))
    shutil.rmtree(tmp)
    return root


def test_planar_drive_leaves_the_height_unobservable_and_keeps_the_prior(tmp_path):
    root = _planar_collection(tmp_path / "flat")
    path = _rec(root)
    T_true = _plant(path, 10.0, 1.0)
    cal = run_calibrate(root, params=CalibrateParams(**FAST)).trials[0]
    z = cal.parameters[5]
    assert z["name"] == "translation along body z" and not z["observable"] and z["stderr"] is None
    assert any("translation along body z" in d for d in cal.unobservable), cal.unobservable
    assert any("rotates about one axis only (the body vertical)" in d for d in cal.unobservable)
    # the prior's height is kept, the rest is estimated
    assert cal.T_body_camera[2, 3] == pytest.approx(cal.T_body_camera_prior[2, 3], abs=1e-4)
    err = correction(T_true, cal.T_body_camera)
    assert np.all(np.abs(err[:3]) < 0.2), err


def _split(yard: Path, root: Path) -> Path:
    """Two trials of one rig: the yard's trial cut in two halves; the second's camera clock runs 40 ms further
    behind (its stamps shifted by -40 ms), so the trials have different offsets but one extrinsic."""
    shutil.copytree(yard, root)
    src = _rec(root)
    tmp = root / "src.h5"
    os.replace(src, tmp)
    with Recording(tmp) as rec:
        half = rec.num_frames // 2
        for name, frames, shift in (("trial_000", range(half), 0.0), ("trial_001", range(half - 4, rec.num_frames),
                                                                       -0.04)):
            (root / "trials" / name).mkdir(exist_ok=True)
            with RecordingWriter(root / "trials" / name / "recording.h5", name, rec.info, source=rec.attrs["root"]
                                 ["source"]) as w:
                for i in frames:
                    w.add_frame(rec.color(i), rec.depth_raw(i), float(rec.stamps[i]) + shift)
                w.set_mocap(rec.mocap_stamps, rec.mocap_poses)
    tmp.unlink()
    return root


def test_pooled_trials_share_one_extrinsic_and_have_an_offset_each(yard, tmp_path):
    root = _split(yard, tmp_path / "pooled")
    T_true = _plant(_rec(root, "trial_000"), 10.0, 1.0)
    _plant(_rec(root, "trial_001"), 10.0, 1.0)
    report = run_calibrate(root, params=CalibrateParams(**FAST))
    a, b = report.trials
    assert a.pooled_with == b.pooled_with == ["trial_000", "trial_001"]
    assert np.array_equal(a.T_body_camera, b.T_body_camera)
    assert (a.clock_offset - 0.03) * 1e3 == pytest.approx(0, abs=5)
    assert (b.clock_offset - 0.07) * 1e3 == pytest.approx(0, abs=5)
    err = correction(T_true, a.T_body_camera)
    assert np.all(np.abs(err[:3]) < 0.25), err


def test_store_writes_atomically_and_is_refused_on_a_changed_recording(yard, tmp_path, monkeypatch):
    root = _copy(yard, tmp_path)
    path = _rec(root)
    params = CalibrateParams(**FAST)
    (cal,) = calibrate_trials([path], ["trial_000"], params)
    # the recording changes after the estimate (another stage rewrote it): refused, nothing stored
    with h5py.File(path, "r+") as f:
        f.attrs["source"] = f.attrs["source"]
    before = path.read_bytes()
    with pytest.raises(CtemError, match="changed since the estimate"):
        store_calibration(cal)
    assert path.read_bytes() == before and not cal.stored
    # a failure while storing leaves the original as it was, and no temporary file behind
    cal.recording_fingerprint = cal_run.fingerprint(path)  # as if estimated from the recording as it is now
    real = cal_run.Recording

    def broken(p):
        if Path(p) != path:
            raise CtemError(f"{p}: simulated failure")
        return real(p)

    import ctem.io.recording as recording_module  # the copy is checked where recordings are rewritten

    monkeypatch.setattr(recording_module, "Recording", broken)
    with pytest.raises(CtemError, match="simulated"):
        store_calibration(cal)
    monkeypatch.setattr(recording_module, "Recording", real)
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir() if p.name.startswith(".")) == []
    # --store: the estimate goes into the recording, the report says so
    assert main(["-q", "calibrate", str(root), "--store", "--points", "300"]) == 0
    saved = read_json(path.parent / "calibrate.json", "calibrate")
    with Recording(path) as rec:
        assert saved["stored"] is True
        assert np.allclose(rec.info.T_body_camera, saved["T_body_camera"]["estimate"])
        assert rec.info.clock_offset == pytest.approx(saved["clock_offset_s"]["estimate"])
    # a second run refuses to replace the report without --overwrite
    assert main(["-q", "calibrate", str(root), "--points", "300"]) == 1


@pytest.mark.parametrize("args, message", [
    (["--search-mm", "0"], "error: --search-mm must be > 0, got 0"),
    (["--search-deg", "nan"], "error: --search-deg must be a finite number, got nan"),
    (["--search-s", "-1"], "error: --search-s must be > 0, got -1"),
])
def test_a_search_range_not_finite_or_not_positive_is_one_error_line(yard, capsys, args, message):
    assert main(["calibrate", str(yard), *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [message]
    assert not (yard / "trials" / "trial_000" / "calibrate.json").exists()


def _rewrite(yard: Path, root: Path, *, depth: bool = True, still: bool = False) -> Path:
    """The yard's trial rewritten without depth, or with the body standing still."""
    shutil.copytree(yard, root)
    path = _rec(root)
    tmp = root / "src.h5"
    os.replace(path, tmp)
    with Recording(tmp) as rec, RecordingWriter(path, rec.trial, rec.info, source="test") as w:
        for i in range(rec.num_frames):
            w.add_frame(rec.color(i), rec.depth_raw(i) if depth else np.zeros(rec.shape, np.uint16),
                        float(rec.stamps[i]))
        poses = rec.mocap_poses.copy()
        if still:
            poses[:] = poses[0]
        w.set_mocap(rec.mocap_stamps, poses)
    tmp.unlink()
    return root


@pytest.mark.parametrize("kind, message", [
    ("no depth", "no frame of the trial has valid depth"),
    ("still", "too little motion for the extrinsic or the clock offset to be observable; record the rig turning"),
])
def test_a_trial_without_depth_or_motion_is_one_error_line_and_nothing_is_written(yard, tmp_path, capsys, kind,
                                                                                   message):
    root = _rewrite(yard, tmp_path / "bad", depth=kind != "no depth", still=kind == "still")
    before = _rec(root).read_bytes()
    assert main(["calibrate", str(root), "--store"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert _rec(root).read_bytes() == before
    assert not (root / "trials" / "trial_000" / "calibrate.json").exists()


def test_sevenscenes_planted_error_is_removed_in_observable_directions(tmp_path):
    """Real data (7-Scenes: poses from dense tracking, one a frame at 30 Hz, so the extrinsic only, and depth only:
    its colour is not registered to its depth). The tracked poses and the given intrinsics agree best with an
    extrinsic of their own (not exactly the identity), so the truth here is the estimate from the unplanted
    recording: with a planted error the estimate comes back to it in the observable directions."""
    from ctem.io.importers import import_rgbd
    from ctem.io.importers.params import ImportRgbdParams

    src = real_data("7scenes-redkitchen")
    params = CalibrateParams(clock=False, photometric=0.0, points=500)
    cals = []
    for name, plant in (("given", False), ("planted", True)):
        root = tmp_path / name
        import_rgbd(src, root, "kitchen", params=ImportRgbdParams(format="7scenes"))
        if plant:
            _plant(_rec(root, "kitchen"), 5.0, 0.5)
        cals.append(run_calibrate(root, params=params).trials[0])
    given, planted = cals
    before = correction(given.T_body_camera, planted.T_body_camera_prior)
    err = correction(given.T_body_camera, planted.T_body_camera)
    obs = np.array([p["observable"] for p in planted.parameters[:6]])
    assert obs.sum() >= 3, planted.unobservable
    assert np.linalg.norm(before[:3]) > 0.45
    assert np.all(np.abs(err[:3][obs[:3]]) < 0.3), err
    assert np.all(np.abs(err[3:][obs[3:]]) < 3.0), err
