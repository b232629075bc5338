"""The import a user meets with a real recording (issue 28): pose streams at any rate and the pose-gap rule, a clock
offset on per-frame poses, pose CSVs through a column mapping, lens distortion, JPEG sources kept compact, help and
tables at 80 columns; and the DTTD excerpt (../shared/data) imported by the commands docs/recording-and-import.md
shows, with the warp check that its poses and extrinsic are read the right way round."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from conftest import real_data
from import_fixtures import color_of, depth_of, pose_at, write_color, write_depth
from PIL import Image

from ctem.cli import main
from ctem.errors import CtemError
from ctem.geometry.se3 import invert
from ctem.geometry.trajectory import MIN_POSE_GAP, POSE_GAP_FACTOR, PoseTrajectory, pose_gap_limit
from ctem.io.importers import import_rgbd
from ctem.io.importers.calibration import Calibration
from ctem.io.importers.params import ImportRgbdParams
from ctem.io.recording import Recording
from ctem.io.schema import read_json

K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])


def make_folder(root: Path, frame_stamps, pose_stamps, *, suffix: str = ".png", offset: float = 0.0,
                distortion=None, K_=K, images=None) -> Path:
    """A folder-format source: colour/depth named by stamp, calibration.json, a plain mocap.csv (poses of
    :func:`pose_at`)."""
    root.mkdir(parents=True)
    for k, t in enumerate(frame_stamps):
        color, depth = (color_of(k), depth_of(k)) if images is None else images(k)
        write_color(root / "color" / f"{t:.6f}{suffix}", color)
        write_depth(root / "depth" / f"{t:.6f}.png", depth)
    h, w = (color_of(0) if images is None else images(0)[0]).shape[:2]
    Calibration(K=K_, depth_scale=1000.0, width=w, height=h, clock_offset=offset, distortion=distortion).save(
        root / "calibration.json")
    ps = np.asarray(pose_stamps, np.float64)
    rows = ["stamp,tx,ty,tz,qx,qy,qz,qw"] + [",".join(f"{v:.9f}" for v in (t, *p))
                                             for t, p in zip(ps, pose_at(ps), strict=True)]
    (root / "mocap.csv").write_text("\n".join(rows) + "\n")
    return root


def cli(capsys, *args) -> tuple[int, str]:
    """``ctem ARGS`` in this process: exit code and the stderr text."""
    capsys.readouterr()
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


# --- the pose-gap rule ------------------------------------------------------------------------------------------

def _irregular_12hz(rng, start: float, end: float) -> np.ndarray:
    """Poses one per frame of a ~12 Hz camera: intervals 0.083-0.25 s, as the DTTD recording's (issue 28)."""
    steps = rng.choice([0.083, 0.083, 0.083, 0.1, 0.117, 0.133, 0.25], size=int((end - start) / 0.08) + 2)
    return start + np.concatenate([[0.0], np.cumsum(steps)])


@pytest.mark.parametrize("stream", ["10 Hz", "12 Hz irregular", "240 Hz"])
def test_pose_gap_follows_the_stream_and_a_clock_offset_keeps_the_frames(tmp_path, stream):
    rng = np.random.default_rng(4)
    if stream == "10 Hz":
        ps = np.arange(0.0, 6.01, 0.1)
    elif stream == "240 Hz":
        ps = np.arange(0.0, 6.0, 1 / 240)
    else:
        ps = _irregular_12hz(rng, 0.0, 6.0)
    median = float(np.median(np.diff(ps)))
    assert pose_gap_limit(ps) == pytest.approx(max(MIN_POSE_GAP, POSE_GAP_FACTOR * median))
    frames = np.arange(0.5, 5.5, 0.25) + 0.013  # camera stamps between pose samples
    # a clock offset of -0.05 s (the trial: a fixed 0.1 s limit kept 5 of 60 per-frame frames)
    src = make_folder(tmp_path / "src", frames, ps, offset=-0.05)
    out = import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="folder")).path
    with Recording(out / "recording.h5") as rec:
        assert rec.num_frames == len(frames)
        T = rec.camera_poses()  # downstream reads the same rule: every imported frame has its pose
        assert np.allclose(T[:, :3, 3], pose_at(frames - 0.05)[:, :3], atol=0.02 if stream != "240 Hz" else 1e-4)
    assert read_json(out / "import.json", "import").get("dropped", []) == []


def test_a_gap_beyond_the_rule_names_the_frame_the_gap_and_the_option(tmp_path, capsys):
    ps = np.arange(0.0, 6.01, 0.1)  # 10 Hz: the rule allows 0.3 s
    ps = ps[(ps < 2.55) | (ps > 2.95)]  # a 0.5 s gap: 2.5 -> 3.0
    frames = np.arange(0.5, 5.6, 0.2) + 0.01  # 26 frames, 2.51, 2.71 and 2.91 fall in the gap
    src = make_folder(tmp_path / "src", frames, ps)
    code, err = cli(capsys, "import-rgbd", src, tmp_path / "coll", "--trial", "t", "--format", "folder")
    assert code == 0
    assert re.search(r"color/2\.510000\.png left out: mocap time 2\.510000 s falls in a pose gap of 0\.500 s "
                     r"\(2\.500000 to 3\.000000\), longer than max_pose_gap 0\.300 s, the rule: 3 x the median pose "
                     r"interval 0\.1000 s, at least 0\.1 s \(option max_pose_gap\)", err), err
    dropped = read_json(tmp_path / "coll/trials/t/import.json", "import")["dropped"]
    assert [d["name"] for d in dropped] == ["color/2.510000.png", "color/2.710000.png", "color/2.910000.png"]
    # the option that changes it: the frames are kept, and readers of the recording use the same allowance
    import_rgbd(src, tmp_path / "coll", "u", params=ImportRgbdParams(format="folder", max_pose_gap=0.6))
    with Recording(tmp_path / "coll/trials/u/recording.h5") as rec:
        assert rec.num_frames == len(frames) and rec.max_gap == 0.6
        assert rec.camera_poses().shape == (len(frames), 4, 4)
    with Recording(tmp_path / "coll/trials/t/recording.h5") as rec:  # the rule's: frame 2.71 is not there
        assert rec.max_gap is None and 2.71 not in np.round(rec.stamps, 2)
        with pytest.raises(CtemError, match=r"pose gap of 0\.500 s .* the rule: 3 x the median"):
            rec.trajectory().interpolate(2.71)


def test_more_than_max_lost_without_a_pose_is_one_error_and_writes_nothing(tmp_path, capsys):
    ps = np.arange(0.0, 3.01, 0.1)
    frames = np.arange(0.5, 5.0, 0.25)  # 18 frames, 7 after the poses end (39 %)
    src = make_folder(tmp_path / "src", frames, ps)
    code, err = cli(capsys, "import-rgbd", src, tmp_path / "coll", "--trial", "t", "--format", "folder")
    line = one_error_line(err)
    assert code == 1 and "7 of 18 frames have no pose, more than max_lost 20% of the trial" in line
    assert "color/3.000000.png" not in line and "color/3.250000.png (frame stamp 3.250000 s" in line
    assert "outside the pose coverage [0.000000, 3.000000] s" in line
    assert not (tmp_path / "coll" / "trials" / "t").exists()
    code, _ = cli(capsys, "-q", "import-rgbd", src, tmp_path / "coll", "--trial", "t", "--format", "folder",
                  "--max-lost", "0.5")
    assert code == 0


@pytest.mark.parametrize("kind", ["duplicate", "decreasing"])
def test_duplicate_or_decreasing_pose_stamps_name_the_file_and_row(tmp_path, capsys, kind):
    ps = np.arange(0.0, 3.01, 0.1)
    src = make_folder(tmp_path / "src", [1.0, 1.2], ps)
    lines = (src / "mocap.csv").read_text().splitlines()
    row = lines[6].split(",")
    row[0] = lines[5].split(",")[0] if kind == "duplicate" else "0.35"
    lines[6] = ",".join(row)
    (src / "mocap.csv").write_text("\n".join(lines) + "\n")
    code, err = cli(capsys, "import-rgbd", src, tmp_path / "coll", "--trial", "t", "--format", "folder")
    line = one_error_line(err)
    assert code == 1 and f"{src / 'mocap.csv'}, line 7: stamp" in line
    assert not (tmp_path / "coll").exists()


# --- column mapping ---------------------------------------------------------------------------------------------

DTTD_HEAD = ",timestamp,camera_Rotation_X,camera_Rotation_Y,camera_Rotation_Z,camera_Rotation_W,camera_Position_X," \
            "camera_Position_Y,camera_Position_Z,converted_op_timestamp,Frame"
MAPPING = {"version": 1, "stamp": "timestamp", "tx": "camera_Position_X", "ty": "camera_Position_Y",
           "tz": "camera_Position_Z", "qx": "camera_Rotation_X", "qy": "camera_Rotation_Y", "qz": "camera_Rotation_Z",
           "qw": "camera_Rotation_W", "frame": "Frame", "length_unit": "mm"}


def make_export(root: Path, frames: list[int], stamps: np.ndarray) -> Path:
    """Images named NNNNN_color.png / NNNNN_depth.png in one folder, and a per-frame pose CSV in a tool's own
    column names (positions in mm), as DTTD's export."""
    (root / "data").mkdir(parents=True)
    for k, f in enumerate(frames):
        write_color(root / "data" / f"{f:05d}_color.png", color_of(k))
        write_depth(root / "data" / f"{f:05d}_depth.png", depth_of(k))
    p = pose_at(stamps)
    rows = [DTTD_HEAD] + [f"{900 + k},{t:.6f},{q[3]},{q[4]},{q[5]},{q[6]},{q[0] * 1e3},{q[1] * 1e3},{q[2] * 1e3},"
                          f"2022-06-06 15:20:28,{f}" for k, (t, q, f) in enumerate(zip(stamps, p, frames, strict=True))]
    (root / "poses.csv").write_text("\n".join(rows) + "\n")
    Calibration(K=K, depth_scale=1000.0).save(root / "calibration.json")
    (root / "map.json").write_text(json.dumps(MAPPING))
    return root


def _mapped_args(src: Path, coll: Path, mapping: Path | None = None) -> list:
    return ["import-rgbd", src, coll, "--trial", "t", "--format", "folder", "--mocap", src / "poses.csv",
            "--mocap-columns", mapping or src / "map.json", "--color-dir", "data", "--depth-dir", "data",
            "--color-glob", "*_color.png", "--depth-glob", "*_depth.png"]


def test_a_pose_csv_with_its_own_column_names_and_a_frame_column_imports_through_a_mapping(tmp_path, capsys):
    frames = [287, 288, 289, 290, 291, 292]
    stamps = 49.6 + np.cumsum([0, 0.1, 0.117, 0.116, 0.133, 0.1])
    src = make_export(tmp_path / "src", frames, stamps)
    code, err = cli(capsys, "-q", *_mapped_args(src, tmp_path / "coll"))
    assert code == 0, err
    with Recording(tmp_path / "coll/trials/t/recording.h5") as rec:
        np.testing.assert_allclose(rec.stamps, stamps)  # each frame's stamp is its row's
        np.testing.assert_allclose(rec.mocap_poses[:, :3], pose_at(stamps)[:, :3], atol=1e-9)  # mm -> m
        for k in range(len(frames)):
            assert np.array_equal(rec.color(k), color_of(k)) and np.array_equal(rec.depth_raw(k), depth_of(k))
    manifest = read_json(tmp_path / "coll/trials/t/import.json", "import")
    assert [f["color"] for f in manifest["frames"]] == [f"data/{f:05d}_color.png" for f in frames]


def test_a_mapping_naming_a_missing_column_is_one_error_line(tmp_path, capsys):
    src = make_export(tmp_path / "src", [1, 2, 3], np.array([0.0, 0.1, 0.2]))
    bad = dict(MAPPING, qw="camera_Rotation_Q")
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    code, err = cli(capsys, *_mapped_args(src, tmp_path / "coll", tmp_path / "bad.json"))
    line = one_error_line(err)
    assert code == 1 and f"{src / 'poses.csv'}, line 1: no column 'camera_Rotation_Q' (field qw of the mapping " \
                          f"{tmp_path / 'bad.json'})" in line
    assert not (tmp_path / "coll").exists()
    (tmp_path / "bad.json").write_text(json.dumps(dict(MAPPING, tx=7)))  # the schema: names are strings
    code, err = cli(capsys, *_mapped_args(src, tmp_path / "coll", tmp_path / "bad.json"))
    assert code == 1 and "field tx" in one_error_line(err)


def test_a_frame_column_that_does_not_match_the_images_is_one_error_line(tmp_path, capsys):
    src = make_export(tmp_path / "src", [287, 288, 289], np.array([0.0, 0.1, 0.2]))
    lines = (src / "poses.csv").read_text().splitlines()
    lines[1:] = [ln.rsplit(",", 1)[0] + f",{k}" for k, ln in enumerate(lines[1:])]  # frames 0, 1, 2
    (src / "poses.csv").write_text("\n".join(lines) + "\n")
    code, err = cli(capsys, *_mapped_args(src, tmp_path / "coll"))
    line = one_error_line(err)
    assert code == 1 and f"{src / 'data' / '00287_color.png'}: frame 287 has no row in {src / 'poses.csv'} " \
                          "(column 'Frame' holds frames 0..2); the frame index column does not match" in line
    assert not (tmp_path / "coll").exists()


# --- distortion -------------------------------------------------------------------------------------------------

DIST = {"k1": -0.28, "k2": 0.09, "p1": 0.001, "p2": -0.0008, "k3": -0.01}
DH, DW = 120, 160
DK = np.array([[120.0, 0, 79.5], [0, 120.0, 59.5], [0, 0, 1]])


def _scene(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the camera sees along the ray (x, y, 1): a smooth colour pattern and a slanted plane's z-depth (m)."""
    g = 128 + 90 * np.sin(7 * x) * np.cos(5 * y)
    colour = np.stack([g, 255 - g, 128 + 60 * np.sin(4 * (x + y))], -1)
    return np.clip(colour, 0, 255), 1.5 + 0.6 * x + 0.3 * y


def _distorted_frame(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frame a distorted camera (DK, D) records: every pixel looks along its undistorted ray."""
    v, u = np.mgrid[0:DH, 0:DW].astype(np.float64)
    pts = cv2.undistortPointsIter(np.stack([u.ravel(), v.ravel()], -1)[:, None], DK, D, None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10))[:, 0]
    colour, z = _scene(pts[:, 0].reshape(DH, DW), pts[:, 1].reshape(DH, DW))
    return np.round(colour).astype(np.uint8), np.round(z * 1000).astype(np.uint16)


def test_distortion_round_trip_on_a_synthetic_camera(tmp_path):
    D = np.array([DIST.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")])
    color_d, depth_d = _distorted_frame(D)
    src = make_folder(tmp_path / "src", [1.0, 1.1], np.arange(0.0, 2.0, 0.01), K_=DK, distortion=D,
                      images=lambda k: (color_d, depth_d))
    out = import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="folder")).path
    plain = make_folder(tmp_path / "plain", [1.0, 1.1], np.arange(0.0, 2.0, 0.01), K_=DK,
                        images=lambda k: (color_d, depth_d))
    out_plain = import_rgbd(plain, tmp_path / "coll", "p", params=ImportRgbdParams(format="folder")).path
    newK, _ = cv2.getOptimalNewCameraMatrix(DK, D, (DW, DH), 0.0, (DW, DH))
    v, u = np.mgrid[0:DH, 0:DW].astype(np.float64)
    with Recording(out / "recording.h5") as rec, Recording(out_plain / "recording.h5") as rp:
        np.testing.assert_allclose(rec.camera.K, newK)  # the K of the undistorted frames (alpha 0), stored
        truth_c, truth_z = _scene((u - newK[0, 2]) / newK[0, 0], (v - newK[1, 2]) / newK[1, 1])
        inner = (slice(2, -2), slice(2, -2))
        err = np.abs(rec.color(0).astype(float) - truth_c)[inner].mean()
        z = rec.depth(0)
        assert err < 2.0  # grey levels: bilinear resampling of a smooth pattern
        assert np.all(z > 0)  # alpha 0: every output pixel sees the scene, no empty border
        assert np.abs(z - truth_z)[inner].max() < 0.012  # nearest neighbour: within a pixel's depth change
        assert set(np.unique(rec.depth_raw(0))) <= set(np.unique(depth_d))  # no depth is blended
        # without the model the same frames are far from the truth (the round trip is what does it)
        truth_plain, _ = _scene((u - DK[0, 2]) / DK[0, 0], (v - DK[1, 2]) / DK[1, 1])
        assert np.abs(rp.color(0).astype(float) - truth_plain)[inner].mean() > 5 * err


@pytest.mark.parametrize("case", ["nan", "fold"])
def test_distortion_that_is_not_finite_or_folds_the_image_is_one_error_line(tmp_path, capsys, case):
    src = make_folder(tmp_path / "src", [1.0, 1.1], np.arange(0.0, 2.0, 0.01))
    cal = json.loads((src / "calibration.json").read_text())
    if case == "nan":
        cal["distortion"] = {"k1": 0.1}
        text = json.dumps(cal).replace('"k1": 0.1', '"k1": NaN')
    else:  # r_d = r (1 - 0.9 r^2) turns back at r = 0.61, inside the frame (corner radius 0.667)
        cal["distortion"] = {"k1": -0.9}
        text = json.dumps(cal)
    (src / "calibration.json").write_text(text)
    code, err = cli(capsys, "import-rgbd", src, tmp_path / "coll", "--trial", "t", "--format", "folder")
    line = one_error_line(err)
    assert code == 1 and str(src / "calibration.json") in line
    if case == "nan":
        assert "field distortion/k1" in line and "not a finite number" in line
    else:
        assert "color/1.000000.png" in line and "field distortion folds the image" in line and "0.667" in line
    assert not (tmp_path / "coll" / "trials" / "t").exists()


# --- JPEG sources -----------------------------------------------------------------------------------------------

def _photo(k: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(k)
    img = cv2.GaussianBlur(rng.integers(0, 255, (96, 128, 3), dtype=np.uint8), (0, 0), 3)
    return img, np.full((96, 128), 1200 + k, np.uint16)


def test_jpeg_sources_are_stored_as_their_own_bytes_and_decode_on_read(tmp_path):
    src = make_folder(tmp_path / "src", [1.0, 1.1, 1.2], np.arange(0.0, 2.0, 0.01), suffix=".jpg", images=_photo)
    files = sorted((src / "color").iterdir())
    out = import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="folder")).path
    again = import_rgbd(src, tmp_path / "coll2", "t", params=ImportRgbdParams(format="folder")).path
    lossless = import_rgbd(src, tmp_path / "coll", "l",
                           params=ImportRgbdParams(format="folder", color_storage="lossless")).path
    with h5py.File(out / "recording.h5") as f, h5py.File(again / "recording.h5") as g:
        assert "camera/color" not in f
        stored = [bytes(b) for b in f["camera/color_jpeg"][()]]
        assert stored == [p.read_bytes() for p in files]  # the source bytes, unchanged
        assert stored == [bytes(b) for b in g["camera/color_jpeg"][()]]
    assert (out / "recording.h5").read_bytes() == (again / "recording.h5").read_bytes()  # same bytes on re-import
    with Recording(out / "recording.h5") as rec, Recording(lossless / "recording.h5") as rl:
        for k, p in enumerate(files):
            with Image.open(p) as im:
                decoded = np.asarray(im.convert("RGB"))
            assert np.array_equal(rec.color(k), decoded) and np.array_equal(rl.color(k), decoded)
    assert (out / "recording.h5").stat().st_size < (lossless / "recording.h5").stat().st_size


def test_a_stored_jpeg_of_the_wrong_size_is_refused_before_decoding(tmp_path):
    src = make_folder(tmp_path / "src", [1.0, 1.1], np.arange(0.0, 2.0, 0.01), suffix=".jpg", images=_photo)
    out = import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="folder")).path
    import io

    buf = io.BytesIO()
    Image.fromarray(np.zeros((4000, 4000, 3), np.uint8)).save(buf, format="JPEG")
    with h5py.File(out / "recording.h5", "r+") as f:
        f["camera/color_jpeg"][1] = np.frombuffer(buf.getvalue(), np.uint8)
    with Recording(out / "recording.h5") as rec:
        rec.color(0)
        with pytest.raises(CtemError, match=r"/camera/color_jpeg\[1\]: expected a 128x96 \(WxH\) JPEG, got JPEG "
                                            r"4000x4000"):
            rec.color(1)
    with h5py.File(out / "recording.h5", "r+") as f:  # a hostile allowed pose gap
        f["mocap"].attrs["max_gap"] = "0.3; rm -rf"
    with pytest.raises(CtemError, match=r"/mocap attribute max_gap must be a positive number of seconds"):
        Recording(out / "recording.h5")


# --- clock offset on per-frame poses ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def per_frame_yard(tmp_path_factory) -> Path:
    """A synthetic yard (camera 40 ms behind mocap) whose dense mocap is replaced by a 12 Hz stream with +-20 ms of
    jitter, as a tracker that logs one pose per camera frame gives."""
    from scipy.spatial.transform import Rotation

    from ctem.io.layout import Collection
    from ctem.io.recording import RecordingWriter
    from ctem.synth.generate import SynthParams, synth_collection

    root = tmp_path_factory.mktemp("perframe") / "y"
    synth_collection(root, params=SynthParams(1, 48, 135, 240, key_every=12, clock_offset=0.04, sensor="ideal"))
    path = Collection.open(root).trial("trial_000").recording_path
    tmp = path.with_name("dense.h5")
    path.rename(tmp)
    with Recording(tmp) as rec:
        traj = rec.trajectory()
        t = np.arange(traj.start, traj.end, 1 / 12)
        t = np.unique(np.clip(t + np.random.default_rng(0).uniform(-0.02, 0.02, len(t)), traj.start, traj.end))
        T = traj.interpolate(t)
        poses = np.concatenate([T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat()], 1)
        with RecordingWriter(path, rec.trial, rec.info, source=rec.attrs["root"]["source"]) as w:
            for i in range(rec.num_frames):
                w.add_frame(rec.color(i), rec.depth_raw(i), float(rec.stamps[i]))
            w.set_mocap(t, poses)
    tmp.unlink()
    return root


def test_clock_offset_is_estimated_on_per_frame_poses(per_frame_yard, capsys):
    from ctem.labels.clock import ClockOffsetParams, estimate_trial_clock_offset

    est = estimate_trial_clock_offset(per_frame_yard, "trial_000", params=ClockOffsetParams(search=0.2)).estimate
    # 5.9 ms off (the dense 120 Hz stream: within 5 ms, tests/test_clock_offset.py); before, no estimate at all
    assert abs(est.offset - 0.04) < 0.01
    lo, hi = est.interval95
    assert lo < 0.04 < hi and est.consistency > est.consistency_at_stored
    assert len(est.frames) >= 44  # of 48: only frames whose window reaches beyond the poses are left out


def test_clock_offset_messages_name_the_real_cause(tmp_path, capsys):
    frames = np.arange(0.5, 5.5, 0.25)  # 20 frames; poses one per frame, 12 Hz with jitter
    ps = np.unique(np.arange(0.0, 6.0, 1 / 12) + np.random.default_rng(0).uniform(-0.02, 0.02, 72))
    src = make_folder(tmp_path / "src", frames, ps, offset=0.0)
    import_rgbd(src, tmp_path / "coll", "t", params=ImportRgbdParams(format="folder"))
    from ctem.labels.clock import store_clock_offset

    store_clock_offset(tmp_path / "coll/trials/t/recording.h5", 30.0)  # as if the clocks had different epochs
    code, err = cli(capsys, "estimate-clock-offset", tmp_path / "coll")
    line = one_error_line(err)
    assert code == 1 and "only 0 of 20 frames have poses over the whole search window [+29.800, +30.200] s" in line
    assert "20 reach beyond the pose coverage" in line and "do the clocks share an epoch?" in line
    assert "smaller search?" not in line and "pose gap" not in line  # a 0.1 s gap limit blamed every frame


def test_a_trajectory_names_its_rule_in_a_gap_error():
    t = np.array([0.0, 0.1, 0.2, 0.3, 1.0, 1.1])
    traj = PoseTrajectory(t, np.tile([0, 0, 0, 0, 0, 0, 1.0], (6, 1)))
    assert traj.max_gap == pytest.approx(0.3)
    traj.interpolate(0.25)
    with pytest.raises(CtemError, match=r"stamp 0\.500000 s falls in a pose gap of 0\.700 s .* longer than max_gap "
                                        r"0\.300 s, the rule: 3 x the median pose interval 0\.1000 s"):
        traj.interpolate(0.5)


# --- 80 columns -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", [[], ["propagate-labels"], ["import-rgbd"], ["estimate-clock-offset"]])
def test_help_is_readable_at_80_columns(capsys, monkeypatch, command):
    monkeypatch.setenv("COLUMNS", "80")
    capsys.readouterr()
    assert main([*command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "…" not in text and "..." not in text.replace("[ARGS]...", "")
    assert max(len(ln) for ln in text.splitlines()) <= 80
    if command == ["propagate-labels"]:
        assert "--residual-resolution" in text and "estimate-clock-offset" in text
    if not command:
        assert "estimate-clock-offset  Estimate the camera-mocap clock offset from depth" in text


def test_the_clock_offset_table_fits_80_columns():
    from rich.console import Console

    from ctem.cli.options import fit_table

    console = Console(width=80, record=True)
    console.print(fit_table("camera-mocap clock offset (mocap = camera + offset); score: the depth consistency", (
        "trial", "offset ms", "+- ms", "95 % ms", "score", "score at stored", "frames", "stored"),
        [("dttd-scene002-long-name", "-79.8", "13.1", "-105..-54", "0.6318", "0.6121", "57", "no")]))
    text = console.export_text()
    assert "…" not in text and max(len(ln) for ln in text.splitlines()) <= 80
    assert "-105..-54" in text and "0.6121" in text and "score at" in text


# --- the DTTD excerpt -------------------------------------------------------------------------------------------

DTTD_MAPPING = {"version": 1, "stamp": "timestamp", "tx": "camera_Position_X", "ty": "camera_Position_Y",
                "tz": "camera_Position_Z", "qx": "camera_Rotation_X", "qy": "camera_Rotation_Y",
                "qz": "camera_Rotation_Z", "qw": "camera_Rotation_W", "frame": "Frame"}


def dttd_import(tmp: Path, capsys, *extra: str, calibration_edit=None) -> Path:
    """The commands of docs/recording-and-import.md: make-calibration, then import-rgbd with a column mapping."""
    d = real_data("dttd-scene002")
    (tmp / "dttd-columns.json").write_text(json.dumps(DTTD_MAPPING, indent=1))
    code, err = cli(capsys, "-q", "make-calibration", tmp / "dttd-calibration.json", "--K", d / "camera/intrinsic.txt",
                    "--distortion", d / "camera/distortion.txt", "--T-body-camera", d / "camera/extrinsic.txt",
                    "--invert-T", "--depth-scale", "1000")
    assert code == 0, err
    if calibration_edit is not None:
        cal = json.loads((tmp / "dttd-calibration.json").read_text())
        calibration_edit(cal)
        (tmp / "dttd-calibration.json").write_text(json.dumps(cal))
    code, err = cli(capsys, "-q", "import-rgbd", d, tmp / "coll", "--trial", "scene002", "--format", "folder",
                    "--calibration", tmp / "dttd-calibration.json", "--mocap", d / "synchronized_camera_poses.csv",
                    "--mocap-columns", tmp / "dttd-columns.json", "--color-dir", "data", "--depth-dir", "data",
                    "--color-glob", "*_color.jpg", "--depth-glob", "*_depth.png", *extra)
    assert code == 0, err
    return tmp / "coll" / "trials" / "scene002"


@pytest.fixture(scope="module")
def dttd(tmp_path_factory):
    capsys = _NoCapture()
    out = dttd_import(tmp_path_factory.mktemp("dttd"), capsys)
    rec = Recording(out / "recording.h5")
    yield rec, out
    rec.close()


class _NoCapture:
    """capsys for a module fixture (the real one is per test): reads nothing."""

    def readouterr(self):
        return type("R", (), {"err": "", "out": ""})()


def _agreement(rec: Recording, T_wc: np.ndarray, a: int, b: int, tol: float = 0.01) -> float:
    """Share of frame a's depth pixels (every 3rd) that, moved by inv(T_wc[b]) @ T_wc[a] into frame b, land on b's
    depth within ``tol`` metres."""
    cam = rec.camera
    za, zb = rec.depth(a), rec.depth(b)
    v, u = np.nonzero(za[::3, ::3] > 0)
    u, v = u * 3, v * 3
    p = cam.backproject(np.stack([u, v], -1).astype(float), za[v, u])
    T = invert(T_wc[b]) @ T_wc[a]
    uv, z = cam.project(p @ T[:3, :3].T + T[:3, 3])
    ub, vb = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    ok = (z > 0.1) & (ub >= 0) & (ub < cam.width) & (vb >= 0) & (vb < cam.height)
    d = zb[vb[ok], ub[ok]]
    return float(np.mean(np.abs(d[d > 0] - z[ok][d > 0]) < tol))


def test_dttd_imports_by_the_documented_commands(dttd):
    rec, out = dttd
    assert rec.num_frames == 60 and rec.shape == (720, 1280) and rec.color_jpeg
    d = real_data("dttd-scene002")
    K = np.loadtxt(d / "camera/intrinsic.txt")
    D = np.loadtxt(d / "camera/distortion.txt")
    newK, _ = cv2.getOptimalNewCameraMatrix(K, D, (1280, 720), 0.0, (1280, 720))
    np.testing.assert_allclose(rec.camera.K, newK)
    np.testing.assert_allclose(rec.info.T_body_camera, np.linalg.inv(np.loadtxt(d / "camera/extrinsic.txt")))
    per_frame = (out / "recording.h5").stat().st_size / 60 / 1e6
    source = sum(p.stat().st_size for p in (d / "data").iterdir()) / 60 / 1e6
    assert per_frame < 1.5 * source  # 0.51 MB per frame against 0.40 of source files (1.8 decoded)
    assert rec.trajectory().max_gap == pytest.approx(3 * np.median(np.diff(rec.mocap_stamps)))


def test_dttd_poses_and_extrinsic_are_read_the_right_way_round(dttd):
    """Depth of a frame moved into the frame ten later: with the poses as body-to-world and T_body_camera the
    inverse of camera/extrinsic.txt (make-calibration --invert-T) it agrees better than with the file as it is,
    and far better than with the poses inverted or no warp at all."""
    rec, _ = dttd
    T_wb = rec.trajectory().interpolate(rec.stamps)
    E = np.loadtxt(real_data("dttd-scene002") / "camera/extrinsic.txt")
    ways = {"right": T_wb @ invert(E), "extrinsic as is": T_wb @ E, "poses inverted": invert(T_wb) @ invert(E),
            "no warp": np.repeat(np.eye(4)[None], rec.num_frames, 0)}
    score = {k: np.mean([_agreement(rec, T, a, a + 10) for a in range(2, 48, 3)]) for k, T in ways.items()}
    assert score["right"] > score["extrinsic as is"] + 0.05, score
    assert score["right"] > score["no warp"] + 0.15 and score["right"] > score["poses inverted"] + 0.3, score


@pytest.mark.slow  # the 12 Hz case of the smaller test_pose_gap_follows_the_stream_... covers it without real data
def test_dttd_with_a_clock_offset_keeps_its_frames(tmp_path, capsys):
    def offset(cal):
        cal["clock_offset"] = -0.05

    out = dttd_import(tmp_path, capsys, calibration_edit=offset)
    # the fixed 0.1 s gap limit kept 5 of 60 frames here; the stream's rule loses only the first (before the poses)
    dropped = read_json(out / "import.json", "import")["dropped"]
    assert [x["name"] for x in dropped] == ["data/00287_color.jpg"]
    assert math.isclose(json.loads((tmp_path / "dttd-calibration.json").read_text())["clock_offset"], -0.05)


def test_dttd_propagation_from_the_documented_import_is_ahead_of_flow_at_20_frames(dttd):
    """On the recording the documented commands make (frames undistorted), one key, the colour-cluster proxy of
    tools/bench_propagation_real.py: ctem's defaults agree with the target's own clusters better than DIS flow at
    20 frames (0.906 against 0.848; before the pose fit's retry on a finer flow 0.762)."""
    from ctem.labels.colour_clusters import colour_codebook, quantise_colours
    from ctem.labels.propagation import KeyFrame, PropagationParams, propagate_frame

    rec, _ = dttd
    params = PropagationParams(window=20, max_keys=1)
    poses = rec.camera_poses()
    key_color, color = rec.color(0), rec.color(20)
    centres = colour_codebook(key_color)
    key_label, own = quantise_colours(key_color, centres), quantise_colours(color, centres)
    key = KeyFrame.build(0, key_label, rec.depth(0), poses[0], color=key_color, depth_tol=params.depth_tol,
                         fill_all=True)
    res = propagate_frame(rec.depth(20), poses[20], 20, [key], rec.camera, params, target_color=color)
    m = res.label != 255
    ours = float(np.mean(res.label[m] == own[m]))
    grey = [cv2.cvtColor(c, cv2.COLOR_RGB2GRAY) for c in (color, key_color)]
    flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(grey[0], grey[1], None)
    h, w = own.shape
    x = (np.arange(w, dtype=np.float32)[None] + flow[..., 0]).astype(np.float32)
    y = (np.arange(h, dtype=np.float32)[:, None] + flow[..., 1]).astype(np.float32)
    warped = cv2.remap(key_label, x, y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=255)
    mf = warped != 255
    theirs = float(np.mean(warped[mf] == own[mf]))
    assert ours > theirs + 0.02 and m.mean() > 0.7, (ours, theirs, m.mean())
