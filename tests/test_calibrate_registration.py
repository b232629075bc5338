"""``ctem calibrate`` estimates the depth stream's registration error beside the extrinsic: on a realistic-sensor
trial (whose depth is registered to colour with a rotation off by one pixel, known from the synth) the extrinsic
comes out closer to the truth with it than without it, and the registration itself is near the planted one."""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ctem.cli import main
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.io.schema import write_json
from ctem.labels.calibrate import CalibrateParams, calibrate_trials, correction, run_calibrate
from ctem.labels.calibrate import run as cal_run
from ctem.labels.calibrate.run import REPORT_NAME
from ctem.report.calibration import calibration_section
from ctem.synth.generate import SynthParams, synth_collection

FRAMES, H, W = 60, 270, 480
"""A one-pixel misregistration is 0.17 deg at this size; 60 frames: every frame of the default sampling."""


@pytest.fixture(scope="module")
def realistic(tmp_path_factory) -> tuple[Path, np.ndarray, np.ndarray]:
    """(recording, true T_body_camera, true registration (deg about the colour camera's x and y))."""
    root = tmp_path_factory.mktemp("reg") / "y"
    synth_collection(root, params=SynthParams(1, FRAMES, H, W, seed=9, key_every=FRAMES, sensor="realistic"))
    path = Collection.open(root).trial("trial_000").recording_path
    with Recording(path) as rec:
        meta = json.loads(rec.attrs["root"]["source"])
    return path, np.asarray(meta["true_T_body_camera"]), np.asarray(meta["true_depth_registration_deg"])


def _worst(cal, T_true: np.ndarray) -> tuple[float, float]:
    """Largest rotation (deg) and translation (mm) error about / along a body axis, observable ones only."""
    e = correction(T_true, cal.T_body_camera)
    obs = np.array([p["observable"] for p in cal.parameters[:6]])
    return float(np.max(np.abs(e[:3][obs[:3]]))), float(np.max(np.abs(e[3:][obs[3:]])))


def test_the_registration_is_estimated_and_keeps_the_extrinsic_unbiased(realistic):
    path, T_true, q_true = realistic
    with Recording(path) as rec:
        pixel = np.degrees(1.0 / float(rec.camera.K[0][0]))
    assert 0.9 * pixel < np.linalg.norm(q_true) < 1.1 * pixel  # the sensor's one-pixel misregistration
    with_reg = calibrate_trials([path], ["trial_000"], CalibrateParams())[0]
    rows = with_reg.parameters[7:]
    assert [r["name"] for r in rows] == ["depth registration about camera x", "depth registration about camera y"]
    assert all(r["estimated"] and r["observable"] and r["stderr"] is not None and r["unit"] == "deg" for r in rows)
    # the report's section says it is the sensor's and not stored
    write_json(path.parent / REPORT_NAME, with_reg.to_json(), "calibrate")
    problems: list[str] = []
    html = calibration_section(path.parent, problems)
    assert problems == [] and "depth registration about camera y" in html and "never stored" in html
    (path.parent / REPORT_NAME).unlink()
    q = np.array([r["estimate_rel"] for r in rows])
    assert np.max(np.abs(q - q_true)) < 0.12, (q, q_true)
    rot, trans = _worst(with_reg, T_true)
    assert rot < 0.04 and trans < 1.5, (rot, trans)

    without = calibrate_trials([path], ["trial_000"], CalibrateParams(registration=False))[0]
    assert not any(r["estimated"] for r in without.parameters[7:])
    rot0, trans0 = _worst(without, T_true)
    assert rot0 > rot and trans0 > trans, ((rot0, trans0), (rot, trans))


def test_depth_alone_does_not_estimate_the_registration(realistic):
    """Depth against depth sees the camera turned by the registration: the two cannot be told apart without the
    photometric term, so the registration is not estimated there (and nothing is said about it)."""
    path, _, _ = realistic
    cal = calibrate_trials([path], ["trial_000"], CalibrateParams(photometric=0.0, points=500, max_pairs=40,
                                                                   jackknife=4))[0]
    assert not any(r["estimated"] for r in cal.parameters[7:])
    assert not any("registration" in d for d in cal.unobservable)


def test_an_implausible_registration_is_not_stored(realistic, tmp_path, monkeypatch, capsys, caplog):
    """Where colour and depth disagree in a way a small rotation cannot model (a real excerpt measured 8.7 deg),
    the extrinsic estimated beside it is not believable: --store is refused in one line, nothing is written;
    without --store a warning says what to do."""
    path, _, _ = realistic
    root = tmp_path / "coll"
    shutil.copytree(path.parents[2], root)
    rec = root / "trials" / "trial_000" / "recording.h5"
    before = rec.read_bytes()
    real = cal_run.calibrate_trials

    def off(recordings, trials, params):
        cals = real(recordings, trials, replace(params, points=300, max_pairs=30, jackknife=3))
        for c in cals:
            c.parameters[8]["estimate_rel"] = -8.7
        return cals

    monkeypatch.setattr(cal_run, "calibrate_trials", off)
    assert main(["calibrate", str(root), "--store"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if line.startswith("error: ")]
    assert errors == err[-1:] and "Traceback" not in "\n".join(err)  # warnings first, then one error line
    assert "8.70 deg" in err[-1] and "nothing stored" in err[-1] and "photometric weight of 0" in err[-1]
    assert rec.read_bytes() == before and not (rec.parent / "calibrate.json").exists()
    with caplog.at_level(logging.WARNING, logger="ctem.labels.calibrate.run"):
        report = run_calibrate(root)
    assert not report.trials[0].stored and rec.read_bytes() == before
    assert any("8.70 deg" in r.getMessage() for r in caplog.records)
