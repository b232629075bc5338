"""``ctem calibrate`` on a steady arc: a clock offset is exactly a turn of the mount there, so the offset must be
reported unobservable and kept at the prior, on the realistic sensor too (whose noise once made it look
observable)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ctem.io.classes import default_ctem
from ctem.io.layout import Collection
from ctem.labels.calibrate import CalibrateParams, run_calibrate
from ctem.labels.calibrate.observe import arc_direction
from ctem.labels.calibrate.problem import extrinsic
from ctem.synth.generate import SynthParams, make_trial, synth_collection, write_trial

FRAMES, H, W = 40, 135, 240
FAST = dict(points=400, max_pairs=60, jackknife=5)


def _arc_pose(t: float, radius: float, rate: float) -> np.ndarray:
    """T_world_body on a circle: yaw = rate t, body x forward along the circle, z up."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, 0.0, rate * t]).as_matrix()
    T[:3, 3] = [radius * np.sin(rate * t), -radius * np.cos(rate * t), 0.0]
    return T


def test_the_arc_direction_leaves_every_camera_pose_where_it_was():
    """1 ms of offset moves the camera by the body's motion in 1 ms; the mount turned back by arc_direction puts
    it back, up to second order (independent check: poses composed from the circle's closed form)."""
    radius, rate, T0 = 1.6, 0.12, np.eye(4)
    T0[:3, :3] = Rotation.from_euler("xyz", [-100.0, 0.0, -90.0], degrees=True).as_matrix()
    T0[:3, 3] = [0.1, 0.02, 0.9]
    twist = np.r_[0.0, 0.0, rate, radius * rate, 0.0, 0.0]  # body frame: yaw rate, forward speed
    u = arc_direction(twist, T0, 6, 7)
    for t in (0.0, 3.0, 7.5):
        base = _arc_pose(t, radius, rate) @ T0
        for ms in (1.0, 5.0):
            shifted = _arc_pose(t + ms / 1000.0, radius, rate)
            moved = shifted @ T0
            back = shifted @ extrinsic(T0, u[:6] * ms)
            assert np.linalg.norm(moved[:3, 3] - base[:3, 3]) > 0.9 * radius * rate * ms / 1000.0
            assert np.linalg.norm(back[:3, 3] - base[:3, 3]) < 1e-6 * ms**2
            assert np.abs(back[:3, :3] - base[:3, :3]).max() < 1e-8 * ms**2


def _arc_collection(root: Path) -> Path:
    """One realistic-sensor trial on a steady arc over level poses (constant speed and turn rate)."""
    synth_collection(root, params=SynthParams(1, 2, H, W, seed=6, key_every=100, sensor="realistic"))
    trial = make_trial(6, 0, FRAMES, H, W, default_ctem(), 0.0, "realistic")
    trial.path.height_at = None
    yaw = 0.12 * trial.path.times
    trial.path.yaw = yaw
    trial.path.xy = np.stack([4.0 + 1.6 * np.sin(yaw), 3.0 - 1.6 * np.cos(yaw)], -1)
    tmp = root / "build"
    write_trial(trial, tmp, 6, 0, 100)
    os.replace(tmp / "recording.h5", Collection.open(root).trial("trial_000").recording_path)
    shutil.rmtree(tmp)
    return root


def test_a_steady_arc_reports_the_clock_offset_unobservable_and_keeps_it(tmp_path):
    root = _arc_collection(tmp_path / "arc")
    cal = run_calibrate(root, params=CalibrateParams(**FAST)).trials[0]
    offset = cal.parameters[6]
    assert offset["name"].startswith("clock offset") and not offset["observable"] and offset["stderr"] is None
    # the arc's direction is held; the offset moves only by its small share in the observable directions
    assert abs(cal.clock_offset - cal.clock_offset_prior) < 0.5e-3
    assert any("steady arc cannot tell them apart" in d and "clock offset" in d for d in cal.unobservable), \
        cal.unobservable
    assert any("drives a steady arc" in d for d in cal.unobservable)
