"""The synthetic yard: geometric self-consistency, classes, occlusion, determinism, appearance bound."""

from __future__ import annotations

import numpy as np
import pytest

from ctem.cli import main
from ctem.geometry.se3 import relative
from ctem.io.labels import read_label
from ctem.io.layout import Collection
from ctem.io.recording import Recording
from ctem.synth.generate import SynthParams, make_trial, synth_collection


@pytest.fixture(scope="session")
def yard(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "yard"
    synth_collection(root, params=SynthParams(trials=2, frames=14, height=135, width=240, seed=0, workers=1))
    return Collection.open(root)


def _load_trial(col: Collection, trial: str):
    t = col.trial(trial)
    rec = Recording(t.recording_path)
    colors = np.stack([rec.color(i) for i in range(rec.num_frames)])
    labels = np.stack([read_label(t.frame_path("ground_truth", i)) for i in range(rec.num_frames)])
    return rec, colors, labels


def test_layout_and_annotations(yard):
    assert yard.trial_ids() == ["trial_000", "trial_001"]
    t = yard.trial("trial_000")
    assert t.frames_in("ground_truth") == list(range(14))
    assert t.frames_in("annotations") == [0, 10]
    np.testing.assert_array_equal(read_label(t.frame_path("annotations", 10)),
                                  read_label(t.frame_path("ground_truth", 10)))
    with Recording(t.recording_path) as rec:
        assert rec.num_frames == 14 and rec.shape == (135, 240)
        np.testing.assert_allclose(np.diff(rec.stamps), 0.2, atol=0.01)  # 5 Hz
        np.testing.assert_allclose(np.median(np.diff(rec.mocap_stamps)), 1 / 120, atol=1e-4)  # 120 Hz
        assert rec.mocap_stamps[0] < rec.stamps[0] and rec.mocap_stamps[-1] > rec.stamps[-1]


def test_geometric_self_consistency(yard):
    """Back-project frame i, move it with the recorded mocap poses into frame i+3: depths agree."""
    rec = Recording(yard.trial("trial_000").recording_path)
    cam = rec.camera
    poses = rec.camera_poses()
    agree_shares = []
    for i in (0, 5, 10):
        j = i + 3
        di, dj = rec.depth(i), rec.depth(j)
        valid = di > 0
        pts = cam.backproject_depth(di)[valid]
        T_j_i = relative(poses[i], poses[j])
        pj = pts @ T_j_i[:3, :3].T + T_j_i[:3, 3]
        uv, z = cam.project(pj)
        inside = cam.in_image(uv) & (z > 0)
        u = np.round(uv[inside, 0]).astype(int)
        v = np.round(uv[inside, 1]).astype(int)
        zj = dj[v, u]
        z = z[inside]
        covisible = zj > 0
        # co-visible: not hidden behind something nearer in frame j (z-test with a loose margin)
        rel = np.abs(zj[covisible] - z[covisible]) / z[covisible]
        agree_shares.append(np.mean(rel < 0.03))
        assert covisible.sum() > 0.3 * valid.sum()
    assert min(agree_shares) >= 0.90, agree_shares


def test_all_six_classes_and_rocks_occlude(yard):
    classes = yard.classes
    for trial in yard.trial_ids():
        _, _, labels = _load_trial(yard, trial)
        present = set(np.unique(labels).tolist())
        assert present == set(classes.ids), (trial, present)


def test_rocks_occlude_what_lies_behind():
    from ctem.io.classes import default_ctem

    classes = default_ctem()
    trial = make_trial(0, 0, 14, 135, 240, classes)
    rock = classes.id_of("rock")
    hidden_total = 0
    for k in (0, 7, 13):
        T_wc = trial.path.pose(trial.times[k : k + 1])[0] @ trial.T_body_camera
        r = trial.yard.render(trial.camera, T_wc, shadows=False)
        m = (r.label == rock).ravel()
        d_world = trial.camera.rays().reshape(-1, 3)[m] @ T_wc[:3, :3].T
        behind = trial.yard.raycast(np.broadcast_to(T_wc[:3, 3], d_world.shape), d_world, terrain_only=True)
        t_terrain = behind["t_hit"]
        # rays that meet a rock would have met the ground farther away: the rock hides it
        hit_ground = np.isfinite(t_terrain)
        assert np.all(t_terrain[hit_ground] > r.depth.ravel()[m][hit_ground] - 1e-4)
        hidden_total += int(hit_ground.sum())
    assert hidden_total > 200


def test_same_seed_same_bytes_and_workers_do_not_matter(tmp_path):
    a, b, c, d = tmp_path / "a", tmp_path / "b", tmp_path / "c", tmp_path / "d"
    synth_collection(a, params=SynthParams(trials=2, frames=6, height=36, width=64, seed=3, workers=1))
    synth_collection(b, params=SynthParams(trials=2, frames=6, height=36, width=64, seed=3, workers=2))
    synth_collection(c, params=SynthParams(trials=1, frames=6, height=36, width=64, seed=4, workers=1))
    # a collection that starts at trial 1 (a second campaign numbered on) holds the same trial_001
    synth_collection(d, params=SynthParams(trials=1, frames=6, height=36, width=64, seed=3, workers=0,
                                           first_trial=1))
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    rec = "trials/trial_000/recording.h5"
    assert (a / rec).read_bytes() != (c / rec).read_bytes()
    assert Collection.open(d).trial_ids() == ["trial_001"]
    one = sorted(p.relative_to(d / "trials") for p in (d / "trials").rglob("*") if p.is_file())
    assert one and one == sorted(p.relative_to(a / "trials") for p in (a / "trials" / "trial_001").rglob("*")
                                 if p.is_file())
    for f in one:
        assert (d / "trials" / f).read_bytes() == (a / "trials" / f).read_bytes(), f


def _gaussian_iou(train, test, features) -> np.ndarray:
    """Per-class IoU on ``test`` of one Gaussian per class fitted on ``train`` ((colors, labels) each) over the
    per-pixel ``features(colors) -> (n, f)``."""
    (ca, la), (cb, lb) = train, test
    xa, ya, xb, yb = features(ca), la.ravel(), features(cb), lb.ravel()
    classes = np.unique(ya)
    scores = []
    for c in classes:
        x = xa[ya == c]
        mu, cov = x.mean(0), np.cov(x.T) + 1e-3 * np.eye(x.shape[1])
        d = xb - mu
        scores.append(-0.5 * np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d) - 0.5 * np.linalg.slogdet(cov)[1]
                      + np.log(np.mean(ya == c)))
    pred = classes[np.argmax(scores, axis=0)]
    inter = np.array([np.sum((pred == c) & (yb == c)) for c in classes])
    union = np.array([np.sum((pred == c) | (yb == c)) for c in classes])
    return inter / np.maximum(union, 1)


def _rgb(colors: np.ndarray) -> np.ndarray:
    return colors.reshape(-1, 3).astype(np.float64)


def _rgb_texture(colors: np.ndarray) -> np.ndarray:
    """RGB and the local grey-level spread (5x5 and 11x11) of each pixel."""
    import cv2

    out = []
    for im in colors.astype(np.float32):
        g = im.mean(-1)
        spread = [np.sqrt(np.maximum(cv2.blur(g * g, (k, k)) - cv2.blur(g, (k, k)) ** 2, 0)) for k in (5, 11)]
        out.append(np.concatenate([im, np.log1p(np.stack(spread, -1))], -1))
    return np.stack(out).reshape(-1, 5).astype(np.float64)


def test_colour_alone_does_not_label_another_trial_texture_does(yard):
    """At 135x240 a Gaussian RGB model per class, fitted on one trial, labels the other poorly (stony soil is the
    soil's sand with stones); the local grey-level spread, the stones' texture, adds what colour lacks."""
    a, b = _load_trial(yard, "trial_000")[1:], _load_trial(yard, "trial_001")[1:]
    stony = yard.classes.id_of("stony soil")
    colour = (_gaussian_iou(a, b, _rgb) + _gaussian_iou(b, a, _rgb)) / 2
    texture = (_gaussian_iou(a, b, _rgb_texture) + _gaussian_iou(b, a, _rgb_texture)) / 2
    assert colour.mean() < 0.6 and colour[stony] < 0.35, colour
    assert texture.mean() > colour.mean() + 0.05 and texture[stony] > colour[stony] + 0.2, (texture, colour)


def test_cli_bad_input(tmp_path, capsys):
    out = tmp_path / "col"
    assert main(["synth", str(out), "--trials", "0"]) == 1
    assert "--trials must be >= 1, got 0" in capsys.readouterr().err
    assert main(["synth", str(out), "--height", "-5"]) == 1
    assert not out.exists()
    assert main(["synth", str(out), "--bogus"]) == 2
    assert "No such option" in capsys.readouterr().err
    out.mkdir()
    assert main(["synth", str(out), "--frames", "1", "--height", "16", "--width", "16"]) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    assert main(["-q", "synth", str(out), "--frames", "2", "--height", "16", "--width", "16", "--overwrite"]) == 0
    assert Collection.open(out).trial("trial_000").frames_in("ground_truth") == [0, 1]


def test_cli_negative_seed_and_nan_name_the_parameter(tmp_path, capsys):
    out = tmp_path / "col"
    small = ["--trials", "1", "--frames", "3", "--height", "90", "--width", "160"]
    assert main(["synth", str(out), *small, "--seed", "-1"]) == 1
    err = capsys.readouterr().err
    assert "error: --seed must be >= 0, got -1" in err and "Traceback" not in err
    assert main(["synth", str(out), *small, "--clock-offset", "nan"]) == 1
    assert "error: --clock-offset must be a finite number, got nan" in capsys.readouterr().err
    assert main(["synth", str(out), *small, "--clock-offset", "0.7"]) == 1
    assert "--clock-offset must be <= 0.5, got 0.7" in capsys.readouterr().err
    assert not out.exists()


def test_params_check_themselves_and_the_report_says_what_was_written(tmp_path):
    from ctem.stage import ParamError

    with pytest.raises(ParamError, match="^seed must be >= 0, got -1$"):
        SynthParams(seed=-1)
    with pytest.raises(ParamError, match="^key_every must be >= 1, got 0$"):
        SynthParams(key_every=0)
    assert "workers" not in SynthParams(workers=2).to_json()  # how the work runs, not what it gives
    report = synth_collection(tmp_path / "c", params=SynthParams(trials=1, frames=2, height=16, width=16, workers=0))
    assert report.path == tmp_path / "c" and report.trial_ids == ["trial_000"]
    assert report.to_json() == {"trial_ids": ["trial_000"], "frames": 2, "height": 16, "width": 16}


# --- issue 18: the rover stays on the yard's traversable terrain -------------------------------------------------
def test_paths_never_leave_the_yard_however_long():
    """Random drives of 1 to 10 minutes keep the body SAFE_MARGIN inside the yard (so the wheels 0.35 m), turn no
    tighter than TURN_RADIUS, and still roam the yard (no endless circling by the edge)."""
    from ctem.synth.path import SAFE_MARGIN, TURN_RADIUS, RoverPath

    for seed, duration in [(s, 60.0) for s in range(16)] + [(100, 300.0), (101, 600.0)]:
        path = RoverPath.random(np.random.default_rng([seed, 7]), duration)
        x, y = path.xy.T
        clearance = min(x.min(), y.min(), 8.0 - x.max(), 6.0 - y.max())
        assert clearance >= SAFE_MARGIN - 1e-6, (seed, clearance)
        ds = np.hypot(*np.diff(path.xy, axis=0).T)
        curvature = np.abs(np.diff(path.yaw)) / ds
        assert curvature.max() <= 1.0 / TURN_RADIUS * (1 + 1e-6), (seed, curvature.max())
        if duration >= 300:
            assert np.ptp(x) > 3.0 and np.ptp(y) > 2.0, (seed, np.ptp(x), np.ptp(y))


def test_turning_circles_fit_only_inside():
    from ctem.synth.path import SAFE_MARGIN, TURN_RADIUS, RoverPath, turning_circles

    bounds = (0.0, 8.0, 0.0, 6.0)
    assert [s for s, _ in turning_circles(np.array([4.0, 3.0]), 0.0, bounds)] == [1.0, -1.0]
    # heading along the lower edge, just inside the margin: only the left turn (away from it) fits
    edge = np.array([4.0, SAFE_MARGIN + 0.01])
    assert [s for s, _ in turning_circles(edge, 0.0, bounds)] == [1.0]
    # the left circle's centre lies TURN_RADIUS above the rover: its bottom touches y = margin + 0.01
    assert turning_circles(edge, 0.0, bounds)[0][1] == pytest.approx(0.01)
    assert turning_circles(edge + [0.0, 2.0], 0.0, bounds)[0][1] == pytest.approx(6.0 - 2 * SAFE_MARGIN - 2.01
                                                                               - 2 * TURN_RADIUS)
    assert turning_circles(np.array([4.0, SAFE_MARGIN + 0.01]), -np.pi / 2, bounds) == []  # facing the edge
    with pytest.raises(ValueError, match="too small to turn in"):
        RoverPath.random(np.random.default_rng(0), 5.0, bounds=(0.0, 3.0, 0.0, 3.0))


@pytest.mark.parametrize("seed,index", [(3, 0), (0, 19), (0, 21), (2, 19)])
def test_long_trials_wheels_stay_on_traversable_terrain(seed, index):
    """``ctem synth --trials 24 --frames 100`` (and seed 3 at 135x240) failed: the path left the yard and the wheel
    contacts landed on background. These trials' paths came out 0.18-0.52 m outside the yard then. The wheels
    drive on soil, stony soil, gravel and bedrock only (never on a rock, never off the yard)."""
    from ctem.io.classes import default_ctem
    from ctem.synth.wheels import simulate_wheels

    classes = default_ctem()
    trial = make_trial(seed, index, 100, 36, 64, classes)
    t0, t1 = float(trial.times[0]) - 0.5, float(trial.times[-1]) + 0.5
    log = simulate_wheels(trial.yard, trial.path, classes, np.random.default_rng([seed, index, 3]), t0=t0, t1=t1)
    drivable = {classes.id_of(n) for n in ("soil", "stony soil", "gravel", "bedrock")}
    for name, ch in log.wheels.items():
        assert set(np.unique(ch.truth["truth_class"]).tolist()) <= drivable, name
    pts = trial.path.wheel_points(np.linspace(t0, t1, 500))
    for name, xy in pts.items():
        clearance = min(xy[:, 0].min(), xy[:, 1].min(), 8.0 - xy[:, 0].max(), 6.0 - xy[:, 1].max())
        assert clearance > 0.0, (name, clearance)
