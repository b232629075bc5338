"""import-rgbd --format rosbag: ROS 1 and ROS 2 bags written here with the rosbags writer."""

from __future__ import annotations

import numpy as np
import pytest
from import_fixtures import H, W, color_of, depth_of, pose_at
from rosbags.typesys import Stores, get_typestore

from ctem.cli import main
from ctem.errors import CtemError
from ctem.geometry.se3 import from_quat_trans
from ctem.io.importers import import_rgbd
from ctem.io.importers.params import ImportRgbdParams
from ctem.io.recording import Recording
from ctem.io.schema import read_json

N = 5
T0 = 1_700_000_000.0  # header stamps: T0 + 0.1 k
K = [40.0, 0, 15.5, 0, 41.0, 11.5, 0, 0, 1]


def _ns(t: float) -> int:
    return int(round(t * 1e9))


class BagMaker:
    """Writes sensor_msgs/Image, geometry_msgs/PoseStamped and sensor_msgs/CameraInfo into a ROS 1 or 2 bag."""

    def __init__(self, ros: int):
        self.ros = ros
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    def header(self, t: float, seq: int = 0):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        if self.ros == 1:
            return self.T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id="camera")
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id="camera")

    def image(self, t, array, encoding, pad=0, bigendian=False):
        h, w = array.shape[:2]
        rows = np.ascontiguousarray(array).reshape(h, -1).view(np.uint8)
        if pad:
            rows = np.concatenate([rows, np.full((h, pad), 7, np.uint8)], 1)
        return self.T["sensor_msgs/msg/Image"](header=self.header(t), height=h, width=w, encoding=encoding,
                                               is_bigendian=int(bigendian), step=rows.shape[1], data=rows.ravel())

    def pose(self, t, p7):
        g = self.T
        pose = g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=p7[0], y=p7[1], z=p7[2]),
                                           orientation=g["geometry_msgs/msg/Quaternion"](x=p7[3], y=p7[4], z=p7[5],
                                                                                         w=p7[6]))
        return g["geometry_msgs/msg/PoseStamped"](header=self.header(t), pose=pose)

    def info(self, t):
        g = self.T
        roi = g["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        mats = {"D": np.zeros(5), "K": np.array(K), "R": np.eye(3).ravel(), "P": np.zeros(12)}
        if self.ros == 2:
            mats = {k.lower(): v for k, v in mats.items()}
        return g["sensor_msgs/msg/CameraInfo"](header=self.header(t), height=H, width=W, distortion_model="plumb_bob",
                                                binning_x=0, binning_y=0, roi=roi, **mats)

    def write(self, path, messages):
        """messages: (topic, msgtype, receive time s, message), written in receive-time order."""
        messages = sorted(messages, key=lambda m: m[2])
        if self.ros == 1:
            from rosbags.rosbag1 import Writer

            writer = Writer(path)
        else:
            from rosbags.rosbag2 import Writer

            writer = Writer(path, version=8)
        with writer as w:
            conns = {}
            for topic, typ, _, _ in messages:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ, typestore=self.ts)
            for topic, typ, t, msg in messages:
                data = self.ts.serialize_ros1(msg, typ) if self.ros == 1 else self.ts.serialize_cdr(msg, typ)
                w.write(conns[topic], _ns(t), data)
        return path


def standard_messages(b: BagMaker, depth_encoding="16UC1", color_encoding="bgr8"):
    """Colour received 30 ms and depth 90 ms after their header stamps, poses 200 ms late: only header
    stamps line the frames up."""
    img, dep = "sensor_msgs/msg/Image", "sensor_msgs/msg/Image"
    msgs = []
    for k in range(N):
        t = T0 + 0.1 * k
        c = color_of(k)
        c = c[..., ::-1] if color_encoding == "bgr8" else c
        msgs.append(("/camera/color/image_raw", img, t + 0.03, b.image(t, c, color_encoding, pad=4)))
        if depth_encoding == "16UC1":
            d = b.image(t + 0.002, depth_of(k), "16UC1")
        else:
            m = depth_of(k).astype(np.float32) / 1000.0
            m[0, 0] = np.nan
            m[0, 1] = 0.0
            d = b.image(t + 0.002, m.astype(">f4" if depth_encoding == "32FC1be" else "<f4"), "32FC1",
                        bigendian=depth_encoding == "32FC1be")
        msgs.append(("/camera/depth/image_raw", dep, t + 0.09, d))
    for t in (np.arange(T0 - 0.2, T0 + 0.1 * N + 0.2, 0.01)):
        msgs.append(("/rover/pose", "geometry_msgs/msg/PoseStamped", t + 0.2, b.pose(t, pose_at(t - T0)[0])))
    msgs.append(("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", T0 + 0.031, b.info(T0)))
    return msgs


@pytest.mark.parametrize("ros", [1, 2])
def test_bag_frames_are_synchronised_on_header_stamps(tmp_path, ros):
    b = BagMaker(ros)
    bag = b.write(tmp_path / ("run.bag" if ros == 1 else "run_bag"), standard_messages(b))
    out = import_rgbd(bag, tmp_path / "coll", "r", params=ImportRgbdParams(format="rosbag")).path
    with Recording(out / "recording.h5") as rec:
        assert rec.num_frames == N
        np.testing.assert_allclose(rec.stamps, T0 + 0.1 * np.arange(N), atol=1e-6)
        for k in range(N):
            assert np.array_equal(rec.color(k), color_of(k))  # bgr8 with row padding, decoded
            assert np.array_equal(rec.depth_raw(k), depth_of(k))
        np.testing.assert_allclose(rec.info.K, np.reshape(K, (3, 3)))
        assert rec.depth_scale == 1000.0 and np.array_equal(rec.info.T_body_camera, np.eye(4))
        # poses at their header stamps (received 0.2 s late): the camera pose at frame k is pose_at(0.1 k)
        np.testing.assert_allclose(rec.camera_poses(), from_quat_trans(pose_at(0.1 * np.arange(N))), atol=1e-5)
    manifest = read_json(out / "import.json", "import")
    assert manifest["options"]["pose_topic"] == "/rover/pose"
    assert manifest["frames"][1]["depth"].startswith("/camera/depth/image_raw@1700000000.10")


def test_ros2_depth_in_metres_32fc1_and_topic_choice(tmp_path):
    b = BagMaker(2)
    msgs = standard_messages(b, depth_encoding="32FC1be", color_encoding="rgb8")
    msgs.append(("/camera/left/image_raw", "sensor_msgs/msg/Image", T0, b.image(T0, color_of(0), "rgb8")))
    bag = b.write(tmp_path / "bag32", msgs)
    with pytest.raises(CtemError, match="several colour image topics .*color_topic"):
        import_rgbd(bag, tmp_path / "coll", "r", params=ImportRgbdParams(format="rosbag"))
    assert main(["-q", "import-rgbd", str(bag), str(tmp_path / "coll"), "--trial", "r", "--format", "rosbag",
                 "--color-topic", "/camera/color/image_raw"]) == 0
    with Recording(tmp_path / "coll" / "trials" / "r" / "recording.h5") as rec:
        want = depth_of(2)
        want[0, 1] = 0  # NaN and 0 m are invalid
        assert np.array_equal(rec.depth_raw(2), want)
        assert np.array_equal(rec.color(4), color_of(4))


def test_bag_bad_input(tmp_path):
    b = BagMaker(1)
    msgs = standard_messages(b)
    msgs.append(("/camera/ir", "sensor_msgs/msg/Image", T0, b.image(T0, color_of(0)[..., :2].copy(), "yuv422")))
    bag = b.write(tmp_path / "bad.bag", msgs)
    with pytest.raises(CtemError, match=r"topic /camera/ir, message 0: unknown image encoding 'yuv422'"):
        import_rgbd(bag, tmp_path / "coll", "r", params=ImportRgbdParams(format="rosbag", color_topic="/camera/ir"))
    # calibration missing: no CameraInfo and no --calibration
    bag2 = b.write(tmp_path / "noinfo.bag", [m for m in standard_messages(b) if "camera_info" not in m[0]])
    with pytest.raises(CtemError, match="no sensor_msgs/CameraInfo topic; give a calibration file \\(calibration\\)"):
        import_rgbd(bag2, tmp_path / "coll", "r", params=ImportRgbdParams(format="rosbag"))
    # a colour frame whose depth is missing
    drop = [m for m in standard_messages(b) if not (m[0] == "/camera/depth/image_raw" and m[2] > T0 + 0.35)]
    bag3 = b.write(tmp_path / "gap.bag", drop)
    with pytest.raises(CtemError, match=r"topic /camera/color/image_raw, message 3 .* no depth image"):
        import_rgbd(bag3, tmp_path / "coll", "r", params=ImportRgbdParams(format="rosbag"))
    out = import_rgbd(bag3, tmp_path / "coll", "r", params=ImportRgbdParams(format="rosbag", skip_unmatched=True)).path
    with Recording(out / "recording.h5") as rec:
        assert rec.num_frames == 3
    (tmp_path / "junk.bag").write_bytes(b"not a bag")
    with pytest.raises(CtemError, match="not a readable ROS bag"):
        import_rgbd(tmp_path / "junk.bag", tmp_path / "coll", "j", params=ImportRgbdParams(format="rosbag"))
