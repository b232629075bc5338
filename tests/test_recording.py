"""Recording format: round trip, and one test per validation error."""

import h5py
import numpy as np
import pytest

from ctem.errors import CtemError
from ctem.io.recording import CameraInfo, Recording, RecordingWriter

H, W = 6, 8
K = np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]])


def info(**kw):
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 1.0]
    return CameraInfo(K=K, width=W, height=H, depth_scale=1000.0, T_body_camera=T, **kw)


def mocap(n=60):
    t = np.linspace(-0.5, 2.0, n)
    pose = np.zeros((n, 7))
    pose[:, 0] = t
    pose[:, 6] = 1.0
    return t, pose


def write(path, frames=3, **kw):
    rng = np.random.default_rng(0)
    colors = rng.integers(0, 256, (frames, H, W, 3), dtype=np.uint8)
    depths = rng.integers(0, 5000, (frames, H, W), dtype=np.uint16)
    with RecordingWriter(path, "t0", info(**kw), source="test", yard_seed=7) as w:
        for i in range(frames):
            w.add_frame(colors[i], depths[i], 0.2 * i)
        w.set_mocap(*mocap())
    return colors, depths


def test_round_trip(tmp_path):
    p = tmp_path / "recording.h5"
    colors, depths = write(p, clock_offset=0.01)
    with Recording(p) as r:
        assert r.num_frames == 3 and r.shape == (H, W) and r.trial == "t0"
        np.testing.assert_array_equal(r.color(2), colors[2])
        np.testing.assert_array_equal(r.depth_raw(1), depths[1])
        np.testing.assert_allclose(r.depth(1), depths[1] / 1000.0, rtol=1e-6)
        np.testing.assert_allclose(r.stamps, [0, 0.2, 0.4])
        assert r.info.clock_offset == 0.01
        np.testing.assert_allclose(r.camera.K, K)
        assert r.attrs["root"]["yard_seed"] == 7
        T = r.camera_poses([1])[0]
        np.testing.assert_allclose(T[:3, 3], [0.2 + 0.01 + 0.1, 0, 1.0], atol=1e-12)
        ds = r._f["camera/color"]
        assert ds.chunks == (1, H, W, 3) and ds.compression == "gzip"


def test_writer_leaves_nothing_on_error(tmp_path):
    p = tmp_path / "recording.h5"
    with pytest.raises(RuntimeError):
        with RecordingWriter(p, "t0", info()) as w:
            w.add_frame(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), 0.0)
            raise RuntimeError("crash")
    assert list(tmp_path.iterdir()) == []



def test_writer_leaves_nothing_when_stopped_while_starting(tmp_path, monkeypatch):
    """An interrupt while the writer sets its file up (before a ``with`` holds it): the file is removed."""
    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(h5py.Group, "create_dataset", stop)
    with pytest.raises(KeyboardInterrupt):
        RecordingWriter(tmp_path / "recording.h5", "t0", info())
    assert list(tmp_path.iterdir()) == []


def test_refuses_overwrite(tmp_path):
    p = tmp_path / "recording.h5"
    write(p)
    with pytest.raises(CtemError, match="already exists"):
        RecordingWriter(p, "t0", info())


@pytest.mark.parametrize(
    "color, depth, stamp, match",
    [
        (np.zeros((H, W), np.uint8), np.zeros((H, W), np.uint16), 1.0, r"/camera/color\[1\]: expected"),
        (np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.uint16), 1.0, r"/camera/color\[1\]"),
        (np.zeros((H, W, 3), np.uint8), np.zeros((H, W + 1), np.uint16), 1.0, r"/camera/depth\[1\]"),
        (np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), 0.0, r"/camera/stamp\[1\]"),
        (np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), np.nan, r"/camera/stamp\[1\]"),
    ],
)
def test_frame_validation(tmp_path, color, depth, stamp, match):
    w = RecordingWriter(tmp_path / "r.h5", "t0", info())
    w.add_frame(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), 0.0)
    with pytest.raises(CtemError, match=match):
        w.add_frame(color, depth, stamp)
    w.abort()


def test_mocap_validation(tmp_path):
    w = RecordingWriter(tmp_path / "r.h5", "t0", info())
    t, pose = mocap()
    bad_t = t.copy()
    bad_t[5] = bad_t[4]
    with pytest.raises(CtemError, match=r"/mocap/stamp: stamps must be strictly increasing; index 5"):
        w.set_mocap(bad_t, pose)
    bad = pose.copy()
    bad[7, 3:] = [0.1, 0, 0, 1]
    with pytest.raises(CtemError, match=r"/mocap/pose: quaternion at index 7 is not unit"):
        w.set_mocap(t, bad)
    bad = pose.copy()
    bad[3, 1] = np.inf
    with pytest.raises(CtemError, match=r"/mocap/pose: non-finite pose at index 3"):
        w.set_mocap(t, bad)
    with pytest.raises(CtemError, match=r"expected shape \(60, 7\)"):
        w.set_mocap(t, pose[:, :6])
    w.abort()


def test_camera_validation(tmp_path):
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(CtemError, match="T_body_camera: not a rigid transform"):
        RecordingWriter(tmp_path / "r.h5", "t0", CameraInfo(K=K, width=W, height=H, T_body_camera=T))
    with pytest.raises(CtemError, match="K must be"):
        RecordingWriter(tmp_path / "r.h5", "t0", CameraInfo(K=-K, width=W, height=H))
    with pytest.raises(CtemError, match="field root/trial"):
        RecordingWriter(tmp_path / "r.h5", "bad trial/name", info())


def test_reader_rejects_corrupt_and_truncated(tmp_path):
    p = tmp_path / "recording.h5"
    write(p)
    data = p.read_bytes()
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(data[: len(data) // 3])
    with pytest.raises(CtemError, match="trunc.h5: not a readable HDF5 recording"):
        Recording(trunc)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all" * 100)
    with pytest.raises(CtemError, match="junk.h5: not a readable HDF5"):
        Recording(junk)
    with pytest.raises(CtemError, match="recording not found"):
        Recording(tmp_path / "missing.h5")


def _tamper(tmp_path, fn):
    p = tmp_path / "recording.h5"
    write(p)
    with h5py.File(p, "r+") as f:
        fn(f)
    return p


def test_reader_validation_names_dataset_and_index(tmp_path):
    def stamps(f):
        f["camera/stamp"][2] = 0.1
    with pytest.raises(CtemError, match=r"/camera/stamp: stamps must be strictly increasing; index 2"):
        Recording(_tamper(tmp_path, stamps))


def test_reader_rejects_bad_quaternion(tmp_path):
    def quat(f):
        f["mocap/pose"][4, 3:] = [0, 0, 0, 2.0]
    with pytest.raises(CtemError, match=r"/mocap/pose: quaternion at index 4 is not unit"):
        Recording(_tamper(tmp_path, quat))


def test_reader_rejects_missing_dataset_and_bad_attrs(tmp_path):
    def drop(f):
        del f["mocap/stamp"]
    with pytest.raises(CtemError, match="missing dataset /mocap/stamp"):
        Recording(_tamper(tmp_path / "a" if (tmp_path / "a").mkdir() is None else tmp_path, drop))

    def attrs(f):
        f["camera"].attrs["depth_scale"] = -1.0
    (tmp_path / "b").mkdir()
    with pytest.raises(CtemError, match="field camera/depth_scale"):
        Recording(_tamper(tmp_path / "b", attrs))


def test_frame_outside_mocap_coverage_names_frame(tmp_path):
    p = tmp_path / "recording.h5"
    with RecordingWriter(p, "t0", info()) as w:
        for i in range(3):
            w.add_frame(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint16), 1.1 * i)
        w.set_mocap(*mocap())  # covers -0.5 .. 2.0 s
    with Recording(p) as r:
        r.camera_poses([0, 1])
        with pytest.raises(CtemError, match=r"frame 2: .*stamp 2\.200000 s is outside the pose coverage") as e:
            r.camera_poses()
        assert "recording.h5" in str(e.value)
